"""The chunk-size head of adaptive action chunking (Wen et al. 2026), shared by the adaptive
policy and the ACT and Diffusion Policy variants: a classifier over a discrete set of chunk sizes,
its cross-entropy term, and the chosen size.

    logits = ChunkSizeHead(num_sizes, hidden)(features [B, F])        -> [B, num_sizes]
    loss, metrics = add_loss(loss, metrics, logits, labels [B], weight)  # + weight * CE
    chosen_size(logits [..., S], sizes) -> int32 [...] (the argmax class's K)
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from aloha_jax.data import chunk_labels


class ChunkSizeHead(nn.Module):
    num_sizes: int
    hidden: Sequence[int] = (256,)
    activation: str = "gelu"  # the adaptive policy's config picks the paper's relu

    @nn.compact
    def __call__(self, x):
        x = x.astype(jnp.float32)
        for h in self.hidden:
            x = getattr(nn, self.activation)(nn.Dense(h)(x))
        return nn.Dense(self.num_sizes)(x)


def add_loss(loss: jax.Array, metrics: dict, logits: jax.Array, labels: jax.Array,
             weight: float) -> tuple[jax.Array, dict]:
    """loss + weight * CE(logits [B, S], labels [B] class indices), with the CE and the head's
    accuracy added to metrics as "ce" and "chunk_acc"."""
    ce = jnp.mean(optax.softmax_cross_entropy_with_integer_labels(logits, labels))
    acc = jnp.mean(jnp.argmax(logits, -1) == labels)
    return loss + weight * ce, {**metrics, "ce": ce, "chunk_acc": acc}


def chosen_size(logits: jax.Array, sizes: Sequence[int]) -> jax.Array:
    return jnp.asarray(sizes, jnp.int32)[jnp.argmax(logits, axis=-1)]


def check_sizes(sizes: Sequence[int], chunk: int) -> tuple[int, ...]:
    """The configured sizes as a tuple; raises unless they are increasing, positive and fit the
    predicted chunk."""
    sizes = chunk_labels.check_sizes(sizes)
    if sizes[-1] > chunk:
        raise ValueError(f"largest chunk size {sizes[-1]} exceeds the predicted chunk of {chunk} actions")
    return sizes
