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

from aloha_jax.decoding.base import ChunkDecoder, Decoder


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
        kw = {} if self.noise_scale == 1.0 else {"noise_scale": self.noise_scale}
        buf = jnp.roll(s["buf"], 1, axis=0).at[0].set(sample_fn(rng, 1, **kw)[0])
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
        return s["buf"][0], jnp.zeros((), jnp.int32)


@dataclasses.dataclass(frozen=True)
class EMA(ChunkDecoder):
    """Exponential moving average of chunks: on each replan the overlap with the running chunk
    is blended beta * running + (1 - beta) * new (recursive: the running chunk is the blend)."""

    beta: float = 0.5

    def plan(self, s, sample_fn, rng, weak_fn=None):
        new = sample_fn(rng, 1)[0]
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
            warm, noise = self.to_init(shift(s["chunk"], self.action_horizon), k_noise, self.noise_scale)
            kw["init_noise"] = jnp.where(s["started"], warm, noise)[None]
        return self._hold(sample_fn(rng, 1, **kw)[0])


def _pairwise(a: jax.Array, b: jax.Array) -> jax.Array:
    """[n, H, A], [m, H, A] -> [n, m] mean over steps of the per-step L2 distance."""
    return jnp.mean(jnp.linalg.norm(a[:, None] - b[None], axis=-1), axis=-1)


@dataclasses.dataclass(frozen=True)
class BID(ChunkDecoder):
    """Bidirectional decoding. Each replan draws `num_samples` chunks from the strong policy and as
    many from the weak one.
      backward coherence: weighted L2 to the previous chosen chunk (advanced by `action_horizon`)
        over their overlap, weights rho^i normalised; the num_samples // num_mode most coherent
        of each set survive (all, on the first step, when there is no previous chunk);
      forward contrast: mean distance to the nearest S // 2 other strong survivors minus mean
        distance to the nearest S // 2 weak survivors, over the whole horizon;
    and the strong survivor minimising backward + forward is executed. Without a weak policy the
    negative term is dropped. Everything is array code: a vmapped argmin, no host round trip."""

    num_samples: int = 15
    num_mode: int = 3
    rho: float = 0.5

    def __post_init__(self):
        super().__post_init__()
        if self.num_samples // self.num_mode < 2:
            raise ValueError(f"BID needs num_samples // num_mode >= 2 survivors, got {self.num_samples}//{self.num_mode}")

    def select(self, strong, weak, prior, started):
        """strong, weak [N, H, A] (weak may be None), prior [H, A] -> index into strong, scores."""
        h = strong.shape[1]
        overlap = h - self.action_horizon
        w = self.rho ** jnp.arange(overlap)
        w = w / w.sum()
        back = lambda c: jnp.sum(jnp.linalg.norm(c[:, :overlap] - prior[None, :overlap], axis=-1) * w, -1)
        b_strong = jnp.where(started, back(strong), 0.0)
        keep = self.num_samples // self.num_mode
        s_idx = jnp.argsort(b_strong)[:keep]  # ties (first step) keep the first `keep` samples
        survivors = strong[s_idx]
        pos = _pairwise(survivors, survivors)
        half = keep // 2
        forward = jnp.mean(jnp.sort(pos, axis=-1)[:, 1:half + 1], axis=-1)  # skip self (distance 0)
        if weak is not None:
            w_idx = jnp.argsort(jnp.where(started, back(weak), 0.0))[:keep]
            neg = _pairwise(survivors, weak[w_idx])
            forward = forward - jnp.mean(jnp.sort(neg, axis=-1)[:, :max(half, 1)], axis=-1)
        score = b_strong[s_idx] + forward
        return s_idx[jnp.argmin(score)], score

    def plan(self, s, sample_fn, rng, weak_fn=None):
        k_s, k_w = jax.random.split(rng)
        strong = sample_fn(k_s, self.num_samples)
        weak = weak_fn(k_w, self.num_samples) if weak_fn is not None else None
        idx, _ = self.select(strong, weak, shift(s["chunk"], self.action_horizon), s["started"])
        return self._hold(strong[idx])
