"""ResNet-18 (He et al.) in Flax with GroupNorm instead of BatchNorm: no pretrained weights can be
fetched, and GroupNorm keeps the network a pure function of its parameters (no batch
statistics to carry), as Diffusion Policy does when it trains its vision encoder from scratch.

Input images [B, H, W, 3] float in [-1, 1]; output feature map [B, H/32, W/32, 8 x width] (512 for ResNet-18's width 64).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


def _groups(channels: int) -> int:
    return max(1, channels // 16)  # Diffusion Policy's replace_bn_with_gn: 16 channels per group


class BasicBlock(nn.Module):
    channels: int
    stride: int = 1
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x):
        conv = lambda c, k, s: nn.Conv(c, (k, k), (s, s), padding=k // 2 if k > 1 else 0,
                                       use_bias=False, dtype=self.dtype)
        y = conv(self.channels, 3, self.stride)(x)
        y = nn.relu(nn.GroupNorm(_groups(self.channels), dtype=self.dtype)(y))
        y = conv(self.channels, 3, 1)(y)
        y = nn.GroupNorm(_groups(self.channels), dtype=self.dtype)(y)
        if self.stride != 1 or x.shape[-1] != self.channels:
            x = nn.GroupNorm(_groups(self.channels), dtype=self.dtype)(conv(self.channels, 1, self.stride)(x))
        return nn.relu(x + y)


class ResNet18(nn.Module):
    """`width` is the first stage's channels (ResNet-18: 64; stages width x 1, 2, 4, 8)."""

    dtype: jnp.dtype = jnp.float32
    width: int = 64

    @nn.compact
    def __call__(self, x):
        w = self.width
        x = nn.Conv(w, (7, 7), (2, 2), padding=3, use_bias=False, dtype=self.dtype)(x.astype(self.dtype))
        x = nn.relu(nn.GroupNorm(_groups(w), dtype=self.dtype)(x))
        x = nn.max_pool(x, (3, 3), (2, 2), padding=((1, 1), (1, 1)))
        for i, c in enumerate((w, 2 * w, 4 * w, 8 * w)):
            x = BasicBlock(c, 1 if i == 0 else 2, self.dtype)(x)
            x = BasicBlock(c, 1, self.dtype)(x)
        return x


class SpatialSoftmax(nn.Module):
    """Expected 2-D keypoint per channel (Levine et al.; Diffusion Policy's image encoder):
    [B, H, W, C] -> 1x1 conv to `keypoints` maps -> softmax over H*W -> [B, 2 * keypoints]."""

    keypoints: int = 32

    @nn.compact
    def __call__(self, x):
        b, h, w, _ = x.shape
        x = nn.Conv(self.keypoints, (1, 1))(x.astype(jnp.float32))
        att = jax.nn.softmax(x.reshape(b, h * w, self.keypoints), axis=1)
        ys, xs = jnp.meshgrid(jnp.linspace(-1, 1, h), jnp.linspace(-1, 1, w), indexing="ij")
        grid = jnp.stack([xs.ravel(), ys.ravel()], -1)  # [H*W, 2]
        return jnp.einsum("bnk,nd->bkd", att, grid).reshape(b, 2 * self.keypoints)
