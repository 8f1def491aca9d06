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
import ml_collections

from aloha_jax.policies import chunking
from aloha_jax.policies.base import Policy, dtype_of, split_obs
from aloha_jax.policies.nets.vit import ViT


def default_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "adaptive"
    c.obs_horizon = 1
    c.horizon = 30  # K_max
    c.action_horizon = 30  # what a plain open-loop decoder would execute; the gate uses K_t
    c.chunk_sizes = (5, 10, 15, 20, 25, 30)
    c.ce_weight = 1.0  # lambda
    c.embed_dim = 768
    c.state_hidden = (512,)
    c.action_head = (512, 256)
    c.chunk_head = (256,)
    c.vit_patch = 16
    c.vit_dim = 256
    c.vit_layers = 4
    c.vit_heads = 8
    c.vit_ff = 512
    c.dropout = 0.0
    c.dtype = "float32"
    c.norm_mode = "meanstd"
    return c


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

    @nn.compact
    def __call__(self, images: dict, state, train: bool = False):
        """images {key: [B, H, W, 3]} in [-1, 1], state [B, D] or None -> (actions [B, K_max, A]
        normalised, chunk-size logits [B, num_sizes])."""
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
                x = nn.gelu(nn.Dense(h, dtype=self.dtype)(x))
            feats.append(x)
        h = nn.gelu(nn.Dense(self.embed_dim, dtype=self.dtype)(jnp.concatenate(feats, axis=-1)))
        x = h
        for width in self.action_head:
            x = nn.gelu(nn.Dense(width, dtype=self.dtype)(x))
        actions = nn.Dense(self.chunk * self.action_size)(x.astype(jnp.float32))
        logits = chunking.ChunkSizeHead(self.num_sizes, tuple(self.chunk_head))(h)
        return actions.reshape(-1, self.chunk, self.action_size), logits


class AdaptivePolicy(Policy):
    def __init__(self, config, normalizer, action_size):
        super().__init__(config, normalizer, action_size)
        if config.obs_horizon != 1:
            raise ValueError(f"the adaptive policy conditions on the current observation: obs_horizon must be 1, "
                             f"got {config.obs_horizon}")
        self.sizes = chunking.check_sizes(config.chunk_sizes, config.horizon)
        vit = dict(patch=config.vit_patch, dim=config.vit_dim, layers=config.vit_layers, heads=config.vit_heads,
                   ff_dim=config.vit_ff, dropout=config.dropout)
        self.net = _Net(config.horizon, self.action_size, len(self.sizes), config.embed_dim,
                        tuple(config.state_hidden), tuple(config.action_head), tuple(config.chunk_head), vit,
                        dtype_of(config.dtype))

    def _inputs(self, obs):
        images, state = split_obs(self.normalizer, obs)
        return {k: v[:, 0] for k, v in images.items()}, (None if state is None else state[:, 0])

    def init(self, rng, batch):
        self.check_batch(batch)
        images, state = self._inputs(batch["obs"])
        return {"params": self.net.init(rng, images, state)["params"]}

    def loss(self, params, batch, rng, train: bool = True):
        self.check_batch(batch)
        images, state = self._inputs(batch["obs"])
        actions = self.normalizer.normalize("action", batch["action"])
        pred, logits = self.net.apply(params, images, state, train, rngs={"dropout": rng})
        valid = ~batch["action_is_pad"][..., None]
        mse = jnp.sum(jnp.square(pred - actions) * valid) / jnp.maximum(jnp.sum(valid) * self.action_size, 1)
        ce = chunking.chunk_ce(logits, batch["chunk_label"])
        acc = jnp.mean(jnp.argmax(logits, -1) == batch["chunk_label"])
        loss = mse + self.config.ce_weight * ce
        return loss, {"loss": loss, "mse": mse, "ce": ce, "chunk_acc": acc}

    def sample_chunk(self, params, obs_history, rng, num_samples: int, return_chunk_size: bool = False):
        """obs_history leaves [1, ...] -> actions [num_samples, K_max, A] (and K_t, int32 scalar,
        with return_chunk_size)."""
        del rng
        images, state = self._inputs(self._add_batch(obs_history))
        pred, logits = self.net.apply(params, images, state, False)
        chunk = jnp.broadcast_to(self.normalizer.unnormalize("action", pred), (num_samples,) + pred.shape[1:])
        if return_chunk_size:
            return chunk, chunking.chosen_size(logits[0], self.sizes)
        return chunk
