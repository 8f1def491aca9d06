"""Image augmentation for training batches: DrQ's random shift (Kostrikov et al. 2020; pad by
edge replication, crop back to the original size at a random offset), which leaves image sizes
and the evaluation path unchanged.

    random_shift(obs, key, pad): every camera image leaf [B, ..., H, W, 3] uint8 of a batch's
    observation (a pytree) shifted by up to +-pad pixels in each direction, one offset per sample
    and camera, the same for a sample's observation steps; other leaves pass through.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from aloha_jax.data.normalize import is_image


def _shift(images: jax.Array, offsets: jax.Array, pad: int) -> jax.Array:
    """images [B, ..., H, W, C], offsets [B, 2] int in [0, 2 pad] -> [B, ..., H, W, C]."""
    def one(img, off):
        lead = img.ndim - 3
        padded = jnp.pad(img, [(0, 0)] * lead + [(pad, pad), (pad, pad), (0, 0)], mode="edge")
        return jax.lax.dynamic_slice(padded, (0,) * lead + (off[0], off[1], 0), img.shape)
    return jax.vmap(one)(images, offsets)


def random_shift(obs: Any, key: jax.Array, pad: int) -> Any:
    """The batch observation with each image leaf randomly shifted by up to `pad` pixels."""
    if pad < 0:
        raise ValueError(f"random_shift pad must be >= 0 pixels, got {pad}")
    leaves, treedef = jax.tree.flatten(obs)
    out = []
    for i, leaf in enumerate(leaves):
        if pad and is_image(leaf):
            offsets = jax.random.randint(jax.random.fold_in(key, i), (leaf.shape[0], 2), 0, 2 * pad + 1)
            leaf = _shift(leaf, offsets, pad)
        out.append(leaf)
    return jax.tree.unflatten(treedef, out)


def has_images(obs: Any) -> bool:
    """Whether an observation pytree holds a camera image leaf."""
    return any(is_image(leaf) for leaf in jax.tree.leaves(obs))
