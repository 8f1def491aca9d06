"""What every policy shares: the interface the trainer and the decoders use, and the mapping of an
observation pytree to network inputs.

    policy.init(rng, batch) -> params
    policy.loss(params, batch, rng, train=True, step=None) -> (scalar, metrics)
    policy.sample_chunk(params, obs_history, rng, num_samples, *, init_noise=None, noise_scale=1.0,
                        with_past=False, return_chunk_size=False) -> [num_samples, chunk_size, A]

Every policy takes that one signature; what it can do is declared, so that decoders read it
instead of probing (`decoding.make`):

    stochastic    several samples differ (a sampler, not one prediction): BID's candidates
    fixed_noise   `init_noise` / `noise_scale` set the sampler's initial noise, and
                  `init_noise_from(chunk, rng, noise_scale)` warm-starts it (warmstart, lowvar)
    sizes         the chunk-size head's K values; non-empty: `return_chunk_size=True` also gives K_t
    past_steps    steps before the current one that `with_past=True` prepends (0: it changes nothing)

A keyword a policy cannot honour is refused the same way by every policy (`check_sample_kw`): a
one-line ValueError naming it. The four policies: ACT (`policies.act`: stochastic through its
prior's z, a chunk-size head with `chunk_sizes`), Diffusion Policy (`policies.diffusion`:
stochastic, fixed noise, past steps obs_horizon - 1, a chunk-size head with `chunk_sizes`),
VQ-BeT (`policies.vqbet`: stochastic through its code sampling), the adaptive policy
(`policies.adaptive`: one deterministic prediction and K_t).

and, for the trainer, two hooks whose defaults do nothing: `policy.optimizer(train_config)` ->
(optax transformation, lr(step)) or None (the trainer's AdamW), and `policy.after_update(old,
new, batch, step)` -> the parameters after an optimiser step (state a policy updates outside the
gradient, e.g. VQ-BeT's EMA codebooks). `step` (the optimiser step, traced) lets a policy trained
in stages pick its stage; the others ignore it.

`batch` is what `aloha_jax.data.dataset` yields, in raw units: obs leaves [B, obs_horizon, ...],
action [B, horizon, A], action_is_pad [B, horizon], chunk_label [B]. `obs_history` is one
episode's last `obs_horizon` observations (leaves [obs_horizon, ...]); the returned chunk starts
at the current step and is in the env's action units (a policy with `past_steps` > 0 also takes
`with_past=True` and then prepends the prediction's past steps). Normalisation happens inside the policy, so
nothing outside it needs the statistics.

A policy with a chunk-size head (`sizes` non-empty: the adaptive policy, or ACT / Diffusion
Policy with `chunk_sizes` set) adds its cross-entropy to the loss and, with
`sample_chunk(..., return_chunk_size=True)`, also returns K_t.
"""

from __future__ import annotations

from typing import Any, Mapping

import jax
import jax.numpy as jnp
import ml_collections

from aloha_jax.data.normalize import Normalizer, flatten_obs, is_image
from aloha_jax.policies.nets import chunk_head

DTYPES = {"float32": jnp.float32, "bfloat16": jnp.bfloat16}


def dtype_of(name: str):
    if name not in DTYPES:
        raise ValueError(f"unknown dtype {name!r}; valid: {sorted(DTYPES)}")
    return DTYPES[name]


def split_obs(normalizer: Normalizer, obs: Any) -> tuple[dict, jax.Array | None]:
    """Normalised observation -> ({camera key: images [..., H, W, 3] in [-1, 1]}, state [..., D] or None).

    Non-image leaves are concatenated (sorted by key) into one state vector.
    """
    obs = flatten_obs(obs)
    norm = normalizer.normalize_obs(obs)
    if not isinstance(obs, Mapping):
        return {}, norm
    images = {k: norm[k] for k in sorted(obs) if is_image(obs[k])}
    rest = [norm[k] for k in sorted(obs) if not is_image(obs[k])]
    return images, (jnp.concatenate(rest, axis=-1) if rest else None)


class Policy:
    """Base of the ACT, Diffusion, VQ-BeT and adaptive policies (see module docstring)."""

    stochastic: bool = True
    fixed_noise: bool = False

    def __init__(self, config: ml_collections.ConfigDict, normalizer: Normalizer, action_size: int):
        self.config = config
        self.normalizer = normalizer
        self.action_size = int(action_size)
        sizes = config.get("chunk_sizes", ())
        self.sizes = chunk_head.check_sizes(sizes, self.chunk_size) if sizes else ()

    def finish_loss(self, loss: jax.Array, metrics: dict, logits, batch: Mapping) -> tuple[jax.Array, dict]:
        """The policy's own loss and metrics, plus the chunk-size head's weighted cross-entropy
        where it has one -> (loss, {"loss", **metrics})."""
        if self.sizes:
            loss, metrics = chunk_head.add_loss(loss, metrics, logits, batch["chunk_label"], self.config.ce_weight)
        return loss, {"loss": loss, **metrics}

    def optimizer(self, train_config):
        """The policy's own optimiser, (tx, lr(step)), or None for the trainer's."""
        return None

    def after_update(self, old, new, batch, step):
        """Parameters after one optimiser step (old -> new from the gradient), given the step's batch."""
        return new

    def sample_chunk(self, params, obs_history, rng, num_samples: int, *, init_noise=None, noise_scale=1.0,
                     with_past: bool = False, return_chunk_size: bool = False):
        """obs_history leaves [obs_horizon, ...] -> actions [num_samples, chunk_size, A] in env
        units ([num_samples, past_steps + chunk_size, A] with `with_past`; with
        `return_chunk_size`, also K_t, an int32 scalar)."""
        raise NotImplementedError

    def check_sample_kw(self, init_noise=None, noise_scale=1.0, return_chunk_size: bool = False) -> None:
        """Raises ValueError where `sample_chunk` is asked what this policy cannot do."""
        scaled = not isinstance(noise_scale, (int, float)) or noise_scale != 1.0
        if not self.fixed_noise and (init_noise is not None or scaled):
            raise ValueError(f"{type(self).__name__} has no sampler noise to set (init_noise / noise_scale are a "
                             "diffusion policy's)")
        if return_chunk_size:
            self.check_chunk_size_head()

    def check_chunk_size_head(self) -> None:
        """Raises ValueError where K_t is asked of a policy without a chunk-size head."""
        if not self.sizes:
            raise ValueError(f"this {type(self).__name__} has no chunk-size head (policy.chunk_sizes is empty)")

    @property
    def obs_horizon(self) -> int:
        return int(self.config.obs_horizon)

    @property
    def horizon(self) -> int:
        """Actions per training window (the network's prediction length)."""
        return int(self.config.horizon)

    @property
    def chunk_size(self) -> int:
        """Actions `sample_chunk` returns: the prediction from the current step on."""
        return self.horizon - self.obs_horizon + 1

    @property
    def past_steps(self) -> int:
        """Steps of the prediction before the current one (Diffusion Policy's obs_horizon - 1:
        its window starts with the observations); `sample_chunk(..., with_past=True)` returns
        them too, [num_samples, past_steps + chunk_size, A]."""
        return self.obs_horizon - 1

    @property
    def action_horizon(self) -> int:
        """Actions an open-loop decoder executes before replanning."""
        return int(self.config.get("action_horizon", self.chunk_size))

    def check_batch(self, batch: Mapping) -> None:
        """Shape check at trace time; raises ValueError naming the mismatch."""
        a = batch["action"]
        if a.ndim != 3 or a.shape[1:] != (self.horizon, self.action_size):
            raise ValueError(f"batch['action'] must be [B, {self.horizon}, {self.action_size}], got {a.shape}")
        for leaf in jax.tree.leaves(batch["obs"]):
            if leaf.ndim < 3 or leaf.shape[1] != self.obs_horizon:
                raise ValueError(f"batch['obs'] leaves must be [B, {self.obs_horizon}, ...], got {leaf.shape}")

    def _add_batch(self, obs_history):
        for leaf in jax.tree.leaves(obs_history):
            if leaf.shape[0] != self.obs_horizon:
                raise ValueError(f"obs_history leaves must be [{self.obs_horizon}, ...], got {leaf.shape}")
        return jax.tree.map(lambda x: x[None], obs_history)
