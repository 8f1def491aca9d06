"""DETR-style transformer layers (post-norm, as ACT's `detr` code: normalize_before=False) and
sinusoidal position embeddings.

Shapes: tokens [B, L, d]; positional embeddings [L, d] (or [B, L, d]) are added to queries and
keys at every layer, as DETR does, never to the values.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp
import numpy as np


def sinusoidal(length: int, dim: int) -> np.ndarray:
    """[length, dim] float32 sine/cosine position table (Vaswani et al.)."""
    pos = np.arange(length)[:, None]
    i = np.arange(dim // 2)[None]
    angle = pos / (10000 ** (2 * i / dim))
    out = np.zeros((length, dim), np.float32)
    out[:, 0::2], out[:, 1::2] = np.sin(angle), np.cos(angle)
    return out


def sinusoidal_2d(h: int, w: int, dim: int, normalize: bool = False) -> np.ndarray:
    """[h * w, dim] table for a feature map, row-major: half the channels encode y, half x.
    normalize=True is DETR's PositionEmbeddingSine(normalize=True) as ACT and LeRobot build it:
    positions 1..n scaled to (0, 2 pi] (n + 1e-6 in the denominator); False: raw positions 0..n-1."""
    half = dim // 2

    def axis(n):
        if not normalize:
            return sinusoidal(n, half)
        pos = np.arange(1, n + 1, dtype=np.float32)[:, None] / np.float32(n + 1e-6) * np.float32(2 * np.pi)
        freq = np.float32(10000) ** (2 * (np.arange(half, dtype=np.float32) // 2) / np.float32(half))
        angle = pos / freq
        return np.where(np.arange(half) % 2 == 0, np.sin(angle), np.cos(angle)).astype(np.float32)

    y = np.repeat(axis(h), w, axis=0)
    x = np.tile(axis(w), (h, 1))
    return np.concatenate([y, x], axis=-1)


class _FF(nn.Module):
    dim: int
    ff_dim: int
    dropout: float
    dtype: jnp.dtype

    @nn.compact
    def __call__(self, x, train):
        y = nn.Dense(self.ff_dim, dtype=self.dtype)(x)
        y = nn.Dropout(self.dropout, deterministic=not train)(nn.relu(y))
        return nn.Dense(self.dim, dtype=self.dtype)(y)


class _Sizes(nn.Module):
    """The sizes every layer and stack here shares (all required, so that a stack's `layers`
    can follow them). `dropout` acts on the residual branches and the feed-forward hidden layer,
    `attention_dropout` on the attention weights."""

    dim: int
    heads: int
    ff_dim: int
    dropout: float
    dtype: jnp.dtype
    attention_dropout: float
    layer_norm_eps: float  # torch's LayerNorm (ACT's) 1e-5; flax's default 1e-6

    def _sizes(self) -> dict:
        return dict(dim=self.dim, heads=self.heads, ff_dim=self.ff_dim, dropout=self.dropout, dtype=self.dtype,
                    attention_dropout=self.attention_dropout, layer_norm_eps=self.layer_norm_eps)

    def _attention(self, train: bool) -> nn.Module:
        # Masks drawn per example and head, as torch's nn.MultiheadAttention (ACT's code) draws
        # them; flax's default (broadcast_dropout=True) shares one [query, key] mask across the
        # batch and the heads.
        return nn.MultiHeadDotProductAttention(self.heads, dtype=self.dtype, dropout_rate=self.attention_dropout,
                                               deterministic=not train, broadcast_dropout=False)

    def _residual(self, x, y, drop: nn.Dropout):
        """Post-norm residual: LayerNorm(x + drop(y)). One Dropout per layer, called for each of
        its residuals, draws them different masks from the layer's own stream."""
        return nn.LayerNorm(epsilon=self.layer_norm_eps, dtype=self.dtype)(x + drop(y))


class EncoderLayer(_Sizes):
    @nn.compact
    def __call__(self, x, pos, train: bool = False, mask=None):
        drop = nn.Dropout(self.dropout, deterministic=not train)
        q = x + pos
        x = self._residual(x, self._attention(train)(q, q, x, mask=mask), drop)
        return self._residual(x, _FF(self.dim, self.ff_dim, self.dropout, self.dtype)(x, train), drop)


class DecoderLayer(_Sizes):
    @nn.compact
    def __call__(self, x, memory, query_pos, memory_pos, train: bool = False):
        drop = nn.Dropout(self.dropout, deterministic=not train)
        q = x + query_pos
        x = self._residual(x, self._attention(train)(q, q, x), drop)
        x = self._residual(x, self._attention(train)(x + query_pos, memory + memory_pos, memory), drop)
        return self._residual(x, _FF(self.dim, self.ff_dim, self.dropout, self.dtype)(x, train), drop)


class Encoder(_Sizes):
    layers: int

    @nn.compact
    def __call__(self, x, pos, train: bool = False, key_valid=None):
        """key_valid: optional [B, L] bool, False for padding tokens no query may attend to."""
        mask = None if key_valid is None else key_valid[:, None, None, :]
        for _ in range(self.layers):
            x = EncoderLayer(**self._sizes())(x, pos, train, mask)
        return x


class Decoder(_Sizes):
    """DETR's decoder, which applies a final LayerNorm to its output."""

    layers: int

    @nn.compact
    def __call__(self, x, memory, query_pos, memory_pos, train: bool = False):
        for _ in range(self.layers):
            x = DecoderLayer(**self._sizes())(x, memory, query_pos, memory_pos, train)
        return nn.LayerNorm(epsilon=self.layer_norm_eps, dtype=self.dtype)(x)
