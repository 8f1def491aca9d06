"""A dense layer initialised as `torch.nn.Linear` is: kernel and bias uniform in +-1/sqrt(fan_in),
for ports whose reference trains from PyTorch's default initialisation (VQ-BeT's MLPs and heads)."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


class TorchLinear(nn.Module):
    """x [..., fan_in] -> [..., features]; computed in `dtype`, parameters float32."""
    features: int
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x):
        bound = 1.0 / jnp.sqrt(x.shape[-1])
        init = lambda key, shape: jax.random.uniform(key, shape, minval=-bound, maxval=bound)
        y = x.astype(self.dtype) @ self.param("kernel", init, (x.shape[-1], self.features)).astype(self.dtype)
        return y + self.param("bias", init, (self.features,)).astype(self.dtype)
