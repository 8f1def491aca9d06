"""VQ-BeT's second stage, network side: the causal GPT over the token sequence (nanoGPT as
LeRobot's `vqbet_utils.GPT`), the code and offset heads, the focal loss and code sampling at a
temperature.

GPT: tokens [B, S, in] -> Dense to `width` + learned positions, `layers` pre-LN blocks (causal
self-attention, `heads` heads; MLP 4 x width with exact GELU; dropout after attention weights,
projections and the embedding), a final LayerNorm and a bias-free Dense to `out` -> [B, S, out].
Weights N(0, 0.02), the residual projections N(0, 0.02 / sqrt(2 layers)), biases 0, as released;
dropout masks drawn per element, as torch's (flax's attention default broadcasts one over the
batch and heads). Matmuls in `dtype`, LayerNorm statistics in float32.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

_INIT = nn.initializers.normal(0.02)


class Block(nn.Module):
    width: int
    heads: int
    layers: int
    dropout: float
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, train: bool):
        proj = nn.initializers.normal(0.02 / jnp.sqrt(2.0 * self.layers))
        s = x.shape[1]
        mask = nn.make_causal_mask(jnp.ones((x.shape[0], s)))
        y = nn.MultiHeadDotProductAttention(self.heads, dtype=self.dtype, kernel_init=_INIT, out_kernel_init=proj,
                                            dropout_rate=self.dropout, broadcast_dropout=False,
                                            deterministic=not train)(nn.LayerNorm(dtype=self.dtype)(x), mask=mask)
        x = x + nn.Dropout(self.dropout, deterministic=not train)(y)
        y = nn.Dense(4 * self.width, dtype=self.dtype, kernel_init=_INIT)(nn.LayerNorm(dtype=self.dtype)(x))
        y = nn.Dense(self.width, dtype=self.dtype, kernel_init=proj)(nn.gelu(y, approximate=False))
        return x + nn.Dropout(self.dropout, deterministic=not train)(y)


class GPT(nn.Module):
    """tokens [B, S, in] -> [B, S, out], each position seeing only itself and earlier ones."""
    width: int = 512
    heads: int = 8
    layers: int = 8
    out: int = 512
    block_size: int = 500
    dropout: float = 0.1
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, tokens, train: bool = False):
        s = tokens.shape[1]
        if s > self.block_size:
            raise ValueError(f"GPT: {s} tokens exceed block_size {self.block_size}")
        pos = self.param("wpe", _INIT, (self.block_size, self.width))[:s]
        x = nn.Dense(self.width, dtype=self.dtype, kernel_init=_INIT)(tokens) + pos
        x = nn.Dropout(self.dropout, deterministic=not train)(x)
        for _ in range(self.layers):
            x = Block(self.width, self.heads, self.layers, self.dropout, self.dtype)(x, train)
        x = nn.LayerNorm(dtype=self.dtype)(x)
        return nn.Dense(self.out, use_bias=False, dtype=self.dtype, kernel_init=_INIT)(x).astype(jnp.float32)


def focal_loss(logits: jax.Array, target: jax.Array, gamma: float = 2.0) -> jax.Array:
    """Mean of -(1 - p_t)^gamma log p_t over the rows: logits [N, K], target [N] int (gamma 0:
    cross-entropy)."""
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits, -1), target[:, None], axis=-1)[:, 0]
    return jnp.mean(-((1.0 - jnp.exp(logp)) ** gamma) * logp)


def sample_codes(rng: jax.Array, logits: jax.Array, temperature: float) -> jax.Array:
    """logits [..., K] -> a code per row [...] int32 drawn from softmax(logits / temperature);
    temperature 0 takes the most likely code."""
    if temperature == 0:
        return jnp.argmax(logits, -1).astype(jnp.int32)
    return jax.random.categorical(rng, logits / temperature, axis=-1).astype(jnp.int32)
