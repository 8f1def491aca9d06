"""A Vision Transformer encoder trained from scratch (the adaptive-chunking paper's image
encoder): the camera views are stacked along channels, cut into patches, embedded, and run
through transformer layers with a [CLS] token whose output is the image feature.

    ViT(...)(images [B, H, W, 3 * views] in [-1, 1]) -> [B, dim]
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from aloha_jax.policies.nets import transformer as tf


class ViT(nn.Module):
    patch: int = 16
    dim: int = 256
    layers: int = 4
    heads: int = 8
    ff_dim: int = 512
    dropout: float = 0.0
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, train: bool = False):
        b, h, w, _ = x.shape
        if h % self.patch or w % self.patch:
            raise ValueError(f"image size {h}x{w} is not a multiple of the patch size {self.patch}")
        x = nn.Conv(self.dim, (self.patch, self.patch), strides=(self.patch, self.patch), dtype=self.dtype)(x)
        x = x.reshape(b, -1, self.dim)
        cls = self.param("cls", nn.initializers.normal(0.02), (1, 1, self.dim))
        x = jnp.concatenate([jnp.broadcast_to(cls, (b, 1, self.dim)).astype(x.dtype), x], axis=1)
        pos = self.param("pos", nn.initializers.normal(0.02), (x.shape[1], self.dim)).astype(self.dtype)
        x = tf.Encoder(self.dim, self.heads, self.ff_dim, self.dropout, self.dtype,
                       attention_dropout=self.dropout, layer_norm_eps=1e-6, layers=self.layers)(x, pos, train)
        return x[:, 0]
