"""Adaptive action chunking (Wen et al. 2026): a shared encoder, an action head regressing K_max
future actions, and a chunk-size head classifying how many of them to execute open loop.

    encoder   state: MLP; images: a ViT over the channel-stacked camera views (trained from
              scratch); both when both are present, concatenated -> Dense(embed_dim)
    action    MLP embed_dim -> action_head... -> K_max * A      (the paper: 768 -> 512 -> 256)
    chunk     ChunkSizeHead over `chunk_sizes` (default {5, 10, ..., 30})
    loss      MSE(actions) + ce_weight * CE(chunk size), ce_weight (lambda) 1

Observations: obs_horizon 1. `sample_chunk(..., return_chunk_size=True)` also returns K_t, which
the gate decoder (`aloha_jax.decoding.Gate`) executes before replanning. The regression is
deterministic, so several samples are copies of one prediction.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp

from aloha_jax.policies.adaptive.config import validate
from aloha_jax.policies.base import Policy, dtype_of, split_obs
from aloha_jax.policies.nets import chunk_head
from aloha_jax.policies.nets.vit import ViT


class _Net(nn.Module):
    chunk: int
    action_size: int
    num_sizes: int
    embed_dim: int
    state_hidden: Sequence[int]
    action_head: Sequence[int]
    chunk_head: Sequence[int]
    vit: dict
    dtype: jnp.dtype
    activation: str = "relu"

    @nn.compact
    def __call__(self, images: dict, state, train: bool = False):
        """images {key: [B, H, W, 3]} in [-1, 1], state [B, D] or None -> (actions [B, K_max, A]
        normalised, chunk-size logits [B, num_sizes])."""
        act = getattr(nn, self.activation)
        feats = []
        if images:
            shapes = {k: v.shape[1:3] for k, v in images.items()}
            if len(set(shapes.values())) > 1:
                raise ValueError(f"channel-stacking needs equal image sizes, got {shapes}")
            stacked = jnp.concatenate([images[k] for k in sorted(images)], axis=-1).astype(self.dtype)
            feats.append(ViT(**self.vit, dtype=self.dtype)(stacked, train))
        if state is not None:
            x = state.astype(self.dtype)
            for h in self.state_hidden:
                x = act(nn.Dense(h, dtype=self.dtype)(x))
            feats.append(x)
        h = act(nn.Dense(self.embed_dim, dtype=self.dtype)(jnp.concatenate(feats, axis=-1)))
        x = h
        for width in self.action_head:
            x = act(nn.Dense(width, dtype=self.dtype)(x))
        actions = nn.Dense(self.chunk * self.action_size)(x.astype(jnp.float32))
        logits = chunk_head.ChunkSizeHead(self.num_sizes, tuple(self.chunk_head), self.activation)(h)
        return actions.reshape(-1, self.chunk, self.action_size), logits


class AdaptivePolicy(Policy):
    stochastic = False  # one prediction per observation

    def __init__(self, config, normalizer, action_size):
        validate(config)
        super().__init__(config, normalizer, action_size)
        vit = dict(patch=config.vit_patch, dim=config.vit_dim, layers=config.vit_layers, heads=config.vit_heads,
                   ff_dim=config.vit_ff, dropout=config.dropout)
        self.net = _Net(config.horizon, self.action_size, len(self.sizes), config.embed_dim,
                        tuple(config.state_hidden), tuple(config.action_head), tuple(config.chunk_head), vit,
                        dtype_of(config.dtype), config.activation)

    def _inputs(self, obs):
        images, state = split_obs(self.normalizer, obs)
        return {k: v[:, 0] for k, v in images.items()}, (None if state is None else state[:, 0])

    def init(self, rng, batch):
        self.check_batch(batch)
        images, state = self._inputs(batch["obs"])
        return {"params": self.net.init(rng, images, state)["params"]}

    def loss(self, params, batch, rng, train: bool = True, step=None):
        self.check_batch(batch)
        images, state = self._inputs(batch["obs"])
        actions = self.normalizer.normalize("action", batch["action"])
        pred, logits = self.net.apply(params, images, state, train, rngs={"dropout": rng})
        valid = ~batch["action_is_pad"][..., None]
        mse = jnp.sum(jnp.square(pred - actions) * valid) / jnp.maximum(jnp.sum(valid) * self.action_size, 1)
        return self.finish_loss(mse, {"mse": mse}, logits, batch)

    def sample_chunk(self, params, obs_history, rng, num_samples: int, *, init_noise=None, noise_scale=1.0,
                     with_past: bool = False, return_chunk_size: bool = False):
        """obs_history leaves [1, ...] -> actions [num_samples, K_max, A] (and K_t, int32 scalar,
        with return_chunk_size): one deterministic prediction, repeated; no past steps."""
        del rng
        self.check_sample_kw(init_noise, noise_scale, return_chunk_size)
        images, state = self._inputs(self._add_batch(obs_history))
        pred, logits = self.net.apply(params, images, state, False)
        chunk = jnp.broadcast_to(self.normalizer.unnormalize("action", pred), (num_samples,) + pred.shape[1:])
        if return_chunk_size:
            return chunk, chunk_head.chosen_size(logits[0], self.sizes)
        return chunk
