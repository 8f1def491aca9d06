"""DDPM noise schedule and the DDPM / DDIM reverse steps (the `diffusers` schedulers Diffusion
Policy uses: squaredcos_cap_v2 betas, epsilon prediction, predicted x0 clipped to [-1, 1],
DDPM variance "fixed_small", DDIM with eta 0). Pure functions of arrays, usable inside lax.scan.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def squaredcos_betas(num_steps: int, max_beta: float = 0.999) -> np.ndarray:
    """Nichol & Dhariwal's cosine schedule: [num_steps] betas."""
    ab = lambda t: np.cos((t + 0.008) / 1.008 * np.pi / 2) ** 2
    t = np.arange(num_steps)
    return np.minimum(1 - ab((t + 1) / num_steps) / ab(t / num_steps), max_beta).astype(np.float64)


def alphas_cumprod(num_steps: int) -> jax.Array:
    return jnp.asarray(np.cumprod(1.0 - squaredcos_betas(num_steps)), jnp.float32)


def add_noise(ac: jax.Array, x0: jax.Array, noise: jax.Array, t: jax.Array) -> jax.Array:
    """q(x_t | x0): x0, noise [B, ...], t [B] int."""
    a = ac[t].reshape((-1,) + (1,) * (x0.ndim - 1))
    return jnp.sqrt(a) * x0 + jnp.sqrt(1 - a) * noise


def _x0(ac, x, eps, t, clip):
    a = ac[t]
    x0 = (x - jnp.sqrt(1 - a) * eps) / jnp.sqrt(a)
    return jnp.clip(x0, -1.0, 1.0) if clip else x0


def ddpm_step(ac: jax.Array, x, eps, t, noise, clip: bool = True):
    """One ancestral step t -> t - 1 (t a scalar int); `noise` ~ N(0, I) scaled by the caller."""
    a_t = ac[t]
    a_prev = jnp.where(t > 0, ac[jnp.maximum(t - 1, 0)], 1.0)
    x0 = _x0(ac, x, eps, t, clip)
    alpha = a_t / a_prev
    beta = 1 - alpha
    mean = (jnp.sqrt(a_prev) * beta * x0 + jnp.sqrt(alpha) * (1 - a_prev) * x) / (1 - a_t)
    var = jnp.maximum((1 - a_prev) / (1 - a_t) * beta, 1e-20)
    return mean + jnp.where(t > 0, jnp.sqrt(var), 0.0) * noise


def ddim_step(ac: jax.Array, x, eps, t, t_prev, clip: bool = True):
    """Deterministic DDIM step t -> t_prev (t_prev < 0 means the final step to x0)."""
    x0 = _x0(ac, x, eps, t, clip)
    a_prev = jnp.where(t_prev >= 0, ac[jnp.maximum(t_prev, 0)], 1.0)
    return jnp.sqrt(a_prev) * x0 + jnp.sqrt(1 - a_prev) * eps
