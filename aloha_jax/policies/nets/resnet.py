"""ResNet-18 (He et al.) in Flax, torchvision's layout. Its norm, `norm`:
- "group" (the default): GroupNorm instead of BatchNorm. No pretrained weights can be fetched,
  and GroupNorm keeps the network a pure function of its parameters (no batch statistics to
  carry), as Diffusion Policy does when it trains its vision encoder from scratch.
- "frozen_batch": BatchNorm at fixed statistics (torchvision's FrozenBatchNorm2d), the norm of
  ACT's and LeRobot's pretrained backbones, for weights imported from them.

Input images [B, H, W, 3], normalised by the policy (in [-1, 1] as `Normalizer.fit` scales them; by
ImageNet's mean and std for weights imported from LeRobot); output feature map [B, H/32, W/32, 8 x width] (512 for ResNet-18's width 64).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


NORMS = ("group", "frozen_batch")


def _groups(channels: int) -> int:
    return max(1, channels // 16)  # Diffusion Policy's replace_bn_with_gn: 16 channels per group


class FrozenBatchNorm(nn.Module):
    """BatchNorm with fixed statistics, as torchvision's FrozenBatchNorm2d: per channel
    (x - running_mean) / sqrt(running_var + 1e-5) * scale + bias, in float32. All four are
    frozen: no gradient reaches them, and `keep_frozen` undoes what weight decay does to them.
    [..., C] -> [..., C]."""

    dtype: jnp.dtype = jnp.float32
    eps: float = 1e-5

    @nn.compact
    def __call__(self, x):
        c = x.shape[-1]
        leaves = [jax.lax.stop_gradient(self.param(name, init, (c,))) for name, init in (
            ("scale", nn.initializers.ones), ("bias", nn.initializers.zeros),
            ("running_mean", nn.initializers.zeros), ("running_var", nn.initializers.ones))]
        scale, bias, mean, var = leaves
        mult = scale * jax.lax.rsqrt(var + self.eps)
        return (x.astype(jnp.float32) * mult + (bias - mean * mult)).astype(self.dtype)


def keep_frozen(old, new):
    """Parameter trees old -> new (one optimiser step) with every FrozenBatchNorm leaf back at
    its old value."""
    def pick(path, o, n):
        return o if any("FrozenBatchNorm" in str(getattr(k, "key", "")) for k in path) else n

    return jax.tree_util.tree_map_with_path(pick, old, new)


def _norm(norm: str, channels: int, dtype) -> nn.Module:
    if norm == "frozen_batch":
        return FrozenBatchNorm(dtype)
    return nn.GroupNorm(_groups(channels), dtype=dtype)


class BasicBlock(nn.Module):
    channels: int
    stride: int = 1
    dtype: jnp.dtype = jnp.float32
    norm: str = "group"

    @nn.compact
    def __call__(self, x):
        conv = lambda c, k, s: nn.Conv(c, (k, k), (s, s), padding=k // 2 if k > 1 else 0,
                                       use_bias=False, dtype=self.dtype)
        y = conv(self.channels, 3, self.stride)(x)
        y = nn.relu(_norm(self.norm, self.channels, self.dtype)(y))
        y = conv(self.channels, 3, 1)(y)
        y = _norm(self.norm, self.channels, self.dtype)(y)
        if self.stride != 1 or x.shape[-1] != self.channels:
            x = _norm(self.norm, self.channels, self.dtype)(conv(self.channels, 1, self.stride)(x))
        return nn.relu(x + y)


class ResNet18(nn.Module):
    """`width` is the first stage's channels (ResNet-18: 64; stages width x 1, 2, 4, 8); `norm`
    one of NORMS."""

    dtype: jnp.dtype = jnp.float32
    width: int = 64
    norm: str = "group"

    @nn.compact
    def __call__(self, x):
        w = self.width
        x = nn.Conv(w, (7, 7), (2, 2), padding=3, use_bias=False, dtype=self.dtype)(x.astype(self.dtype))
        x = nn.relu(_norm(self.norm, w, self.dtype)(x))
        x = nn.max_pool(x, (3, 3), (2, 2), padding=((1, 1), (1, 1)))
        for i, c in enumerate((w, 2 * w, 4 * w, 8 * w)):
            x = BasicBlock(c, 1 if i == 0 else 2, self.dtype, self.norm)(x)
            x = BasicBlock(c, 1, self.dtype, self.norm)(x)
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
