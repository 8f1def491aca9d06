"""VQ-BeT's first stage: a residual VQ-VAE over action chunks (LeRobot's `VqVae`). A chunk
[T, A] of normalised actions, flattened, is encoded by an MLP to a latent [D], quantised by `rvq`
(2 layers of 16 codes as released), and decoded by a mirrored MLP back to [T, A].

The encoder and decoder are trained by gradients (L1 reconstruction + 5 x the commitment loss,
Adam at 1e-3 with coupled L2 decay 1e-4, as the released code's VQ-VAE group), the codebooks by
`rvq.ema_update` after every step.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from aloha_jax.policies.nets.linear import TorchLinear
from aloha_jax.policies.vqbet import rvq

COMMIT_WEIGHT = 5.0  # the released code's weight of the commitment loss against the L1 reconstruction


class MLP(nn.Module):
    """Linear layers (torch's initialisation, as released) with ReLU between them (none after the last)."""
    widths: Sequence[int]

    @nn.compact
    def __call__(self, x):
        for i, w in enumerate(self.widths):
            x = TorchLinear(w)(x)
            if i < len(self.widths) - 1:
                x = nn.relu(x)
        return x


class VQVAE(nn.Module):
    """chunk [B, T, A] <-> latent [B, D]; `hidden` the MLPs' widths (128, 128 as released)."""
    chunk: int
    action_size: int
    dim: int = 256
    hidden: Sequence[int] = (128, 128)

    def setup(self):
        self.encoder = MLP(tuple(self.hidden) + (self.dim,))
        self.decoder = MLP(tuple(self.hidden) + (self.chunk * self.action_size,))

    def encode(self, chunks):
        """[B, T, A] -> [B, D]."""
        return self.encoder(chunks.reshape(chunks.shape[0], -1))

    def decode(self, z):
        """[B, D] -> [B, T, A]."""
        return self.decoder(z).reshape(z.shape[0], self.chunk, self.action_size)

    def __call__(self, chunks):
        return self.decode(self.encode(chunks))


def loss(model: VQVAE, params, codebooks: dict, chunks: jax.Array):
    """chunks [B, T, A] -> (L1 + 5 x commitment, (codes [B, L], residuals [L, B, D], metrics))."""
    z = model.apply(params, chunks, method=VQVAE.encode)
    codes, _, residuals = rvq.quantize(codebooks, z)
    recon = model.apply(params, rvq.quantized_with_gradient(residuals, codebooks, codes), method=VQVAE.decode)
    l1 = jnp.mean(jnp.abs(recon - chunks))
    commit = rvq.commitment_loss(residuals, codebooks, codes)
    return l1 + COMMIT_WEIGHT * commit, (codes, residuals, {"recon_l1": l1, "commitment": commit})


def optimizer(lr=1e-3, weight_decay: float = 1e-4, b1: float = 0.95,
              b2: float = 0.999) -> optax.GradientTransformation:
    """The released VQ-VAE group's torch Adam (LeRobot's betas, its lr and decay): weight decay
    added to the gradient (coupled L2)."""
    return optax.chain(optax.add_decayed_weights(weight_decay), optax.adam(lr, b1=b1, b2=b2))


def init(model: VQVAE, rng: jax.Array, layers: int = 2, codes: int = 16):
    """-> (params, codebooks) for `model`."""
    k_net, k_book = jax.random.split(rng)
    params = model.init(k_net, jnp.zeros((1, model.chunk, model.action_size)))
    return params, rvq.init(k_book, layers, codes, model.dim)
