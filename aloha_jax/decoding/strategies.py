"""Closed-loop decoders over sampled chunks: temporal ensembling (ACT), EMA, warm-start and
low-variance sampling (diffusion), and bidirectional decoding (BID, Liu et al. 2025).

All are per-episode pure state machines (see the package docstring); chunks are
[chunk_size, A] in env units. `plan` receives `sample_fn(rng, n, **kw) -> [n, chunk_size, A]`
and, for BID, `weak_fn` of the same signature.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from aloha_jax.decoding.base import ChunkDecoder, Decoder, PairedWeak


def shift(chunk: jax.Array, k: int = 1) -> jax.Array:
    """[H, A] -> the same chunk advanced k steps, padded with its last action."""
    return jnp.concatenate([chunk[k:], jnp.repeat(chunk[-1:], k, axis=0)], axis=0)


@dataclasses.dataclass(frozen=True)
class TemporalEnsemble(Decoder):
    """ACT's temporal ensembling: a new chunk every step; the action for step t averages every
    stored chunk's prediction for t with weights exp(-m * i), i = 0 the oldest. `noise_scale`
    (diffusion policies only) scales the sampler's initial noise: ACT ensembles deterministic
    predictions (z = 0), and independent diffusion samples averaged across modes cancel out
    (Push-T: 0.013 success at scale 1; scale 0 samples DDIM from x_T = 0, one prediction per
    observation, as ACT's)."""

    m: float = 0.01
    replan_every: int = 1
    noise_scale: float = 1.0

    def init(self, action_size, chunk_size):
        return {"buf": jnp.zeros((chunk_size, chunk_size, action_size)),  # buf[j]: chunk planned j steps ago
                "valid": jnp.zeros((chunk_size,), bool)}

    def plan(self, s, sample_fn, rng, weak_fn=None):
        buf = jnp.roll(s["buf"], 1, axis=0).at[0].set(sample_fn(rng, 1, noise_scale=self.noise_scale)[0])
        return {"buf": buf, "valid": jnp.roll(s["valid"], 1).at[0].set(True)}

    def act(self, s):
        k = s["buf"].shape[0]
        j = jnp.arange(k)
        preds = s["buf"][j, j]  # chunk planned j steps ago, its entry for now: [k, A]
        n = jnp.sum(s["valid"])
        age_rank = n - 1 - j  # 0 for the oldest valid chunk
        w = jnp.where(s["valid"], jnp.exp(-self.m * age_rank), 0.0)
        action = jnp.sum(w[:, None] * preds, 0) / jnp.sum(w)
        return action, s

    def chunk_view(self, s):
        # the ensemble's newest chunk, planned this step: the action is (mostly) its first entry
        return s["buf"][0], jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32)


@dataclasses.dataclass(frozen=True)
class EMA(ChunkDecoder):
    """Exponential moving average of chunks: on each replan the overlap with the running chunk
    is blended beta * running + (1 - beta) * new (recursive: the running chunk is the blend)."""

    beta: float = 0.5

    def plan(self, s, sample_fn, rng, weak_fn=None):
        new = self._sample(sample_fn, rng, 1)[0]
        running = shift(s["chunk"], self.action_horizon)
        blended = jnp.where(s["started"], self.beta * running + (1 - self.beta) * new, new)
        return self._hold(blended)


@dataclasses.dataclass(frozen=True)
class Sampled(ChunkDecoder):
    """Closed/open-loop sampling with the diffusion sampler's knobs: `warmstart` starts the reverse
    process from the previous chunk advanced by `action_horizon` steps (padded by its last action)
    and diffused forward to the sampler's first timestep, instead of pure noise; `noise_scale`
    < 1 is low-variance sampling."""

    warmstart: bool = False
    noise_scale: float = 1.0
    to_init: object = None  # policy.init_noise_from: ([chunk, A] raw, rng, scale) -> (warm, noise) [horizon, A]

    def plan(self, s, sample_fn, rng, weak_fn=None):
        kw = {"noise_scale": self.noise_scale}
        if self.warmstart:
            k_noise, rng = jax.random.split(rng)
            warm, noise = self.to_init(shift(s["chunk"], self.action_horizon)[self.past:], k_noise, self.noise_scale)
            kw["init_noise"] = jnp.where(s["started"], warm, noise)[None]
        return self._hold(self._sample(sample_fn, rng, 1, **kw)[0])


def _pairwise(a: jax.Array, b: jax.Array) -> jax.Array:
    """[n, H, A], [m, H, A] -> [n, m] mean over steps of the per-step L2 distance."""
    return jnp.mean(jnp.linalg.norm(a[:, None] - b[None], axis=-1), axis=-1)


def _contrast(strong: jax.Array, weak: jax.Array | None, released: bool, pos_counts_self: bool = False) -> jax.Array:
    """Forward contrast of each of n strong chunks [n, H, A] against the other strong ones and
    n weak ones (or None) -> [n]: mean distance to its n // 2 nearest other strong chunks minus
    mean distance to its n // 2 nearest weak chunks. `released`: the reference code's
    indexing, where row i of the negative term is weak chunk i's distance to its nearest
    strong chunks, so the subtracted value does not depend on candidate i. `pos_counts_self`:
    the n // 2 nearest strong chunks include the candidate itself (VQ-BeT's reference), so
    n // 2 - 1 others."""
    half = strong.shape[0] // 2
    pos = jnp.mean(jnp.sort(_pairwise(strong, strong), axis=-1)[:, 1:half + (0 if pos_counts_self else 1)], axis=-1)
    if weak is None:
        return pos
    neg = _pairwise(weak, strong) if released else _pairwise(strong, weak)
    return pos - jnp.mean(jnp.sort(neg, axis=-1)[:, :half], axis=-1)


@dataclasses.dataclass(frozen=True)
class BID(ChunkDecoder):
    """Bidirectional decoding. Each replan draws `num_samples` N whole predictions (past steps
    included: Diffusion Policy's t-1) from the strong policy and N from the weak one.
      backward coherence: sum over the overlap with the previous chosen prediction (advanced by
        `action_horizon`) of rho^i-weighted per-step L2 distances, weights normalised, i = 0 the
        first (past) step; the N // num_mode most coherent of each set survive;
      forward contrast (`_contrast`): over the whole prediction, mean distance to the nearest
        half of the other strong survivors minus mean distance to the nearest half of the weak
        survivors;
    and the strong survivor minimising backward + forward is executed. On an episode's first
    plan there is no previous prediction: every sample survives and backward is 0 (the
    reference's rule: 15 + 15 samples, 7 neighbours). Where the previous prediction leaves nothing
    (action_horizon = the whole prediction, VQ-BeT's open loop) every plan is such a first plan:
    the reference's empty prior, forward contrast alone. Without a weak policy the negative term
    is dropped. `released` (the `bid_released` decoder) is the reference code's selection exactly,
    its negative-term indexing included (see `_contrast`); the default is the paper's equation.
    VQ-BeT's reference (`bid_lerobot`) filters by backward coherence but scores the survivors by
    forward contrast alone (`score_back=False`), its positive neighbours counting the candidate
    (`pos_counts_self`).
    Everything is array code: a vmapped argmin, no host round trip."""

    num_samples: int = 15
    num_mode: int = 3
    rho: float = 0.5
    released: bool = False
    score_back: bool = True
    pos_counts_self: bool = False

    def __post_init__(self):
        super().__post_init__()
        if self.num_samples // self.num_mode < 2:
            raise ValueError(f"BID needs num_samples // num_mode >= 2 survivors, got {self.num_samples}//{self.num_mode}")

    def select(self, strong, weak, prior, started):
        """strong, weak [N, H, A] (weak may be None), prior [H, A] (the previous prediction
        advanced by action_horizon), started (bool: prior exists) -> index into strong."""
        overlap, keep = strong.shape[1] - self.action_horizon, self.num_samples // self.num_mode
        contrast = lambda c, w: _contrast(c, w, self.released, self.pos_counts_self)
        first = contrast(strong, weak)
        if overlap == 0:  # nothing of the previous prediction is left to cohere with
            return jnp.argmin(first)
        w = self.rho ** jnp.arange(overlap)
        w = w / w.sum()
        back = lambda c: jnp.sum(jnp.linalg.norm(c[:, :overlap] - prior[None, :overlap], axis=-1) * w, -1)
        b_strong = back(strong)
        s_idx = jnp.argsort(b_strong)[:keep]
        w_surv = None if weak is None else weak[jnp.argsort(back(weak))[:keep]]
        later = contrast(strong[s_idx], w_surv) + (b_strong[s_idx] if self.score_back else 0.0)
        return jnp.where(started, s_idx[jnp.argmin(later)], jnp.argmin(first))

    def plan(self, s, sample_fn, rng, weak_fn=None):
        k_s, k_w = jax.random.split(rng)
        if isinstance(weak_fn, PairedWeak):  # both sets in one call, the same draws as two
            strong, weak = weak_fn.both(k_s, k_w, self.num_samples, **self._past_kw())
        else:
            strong = self._sample(sample_fn, k_s, self.num_samples)
            weak = None if weak_fn is None else self._sample(weak_fn, k_w, self.num_samples)
        idx = self.select(strong, weak, shift(s["chunk"], self.action_horizon), s["started"])
        return self._hold(strong[idx])
