"""Diffusion Policy (Chi et al. 2023), CNN variant: a conditional 1-D U-Net denoises a
`horizon`-step action sequence, FiLM-conditioned on the last `obs_horizon` observations
(state vectors, keypoints, or camera images through ResNet-18 + spatial softmax).

Training: DDPM with `num_train_steps` (100) steps and the squared-cosine schedule, epsilon
prediction, MSE. Sampling runs the reverse process in `lax.scan`, by DDPM (all steps) or DDIM
(`num_inference_steps` of them); its initial noise and noise scale are arguments, so decoders can
warm-start it or lower its variance.

With `chunk_sizes` set, a chunk-size head (Wen et al. 2026's classifier over K) reads the same
observation conditioning; its cross-entropy (weight `ce_weight`) joins the denoising loss, and
`sample_chunk(..., return_chunk_size=True)` also returns K_t, so the adaptive gate can ride on a
multimodal policy (the regression heads average Push-T's two pushing strategies).
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from aloha_jax.policies.base import Policy, dtype_of, split_obs
from aloha_jax.policies.diffusion import schedule
from aloha_jax.policies.diffusion.config import validate
from aloha_jax.policies.nets import chunk_head
from aloha_jax.policies.nets.resnet import ResNet18, SpatialSoftmax
from aloha_jax.policies.nets.unet1d import ConditionalUnet1D


class _Net(nn.Module):
    action_size: int
    down_dims: Sequence[int]
    step_embed_dim: int
    kernel: int
    groups: int
    keypoints: int
    dtype: jnp.dtype
    num_sizes: int = 0
    chunk_head: Sequence[int] = (256,)
    conv_impl: str = "auto"

    def setup(self):
        self.unet = ConditionalUnet1D(self.action_size, tuple(self.down_dims), self.step_embed_dim,
                                      self.kernel, self.groups, self.dtype, self.conv_impl)
        self.backbone = ResNet18(self.dtype)  # one per policy, shared by cameras and time steps
        self.softmax = SpatialSoftmax(self.keypoints)
        if self.num_sizes:
            self.size_head = chunk_head.ChunkSizeHead(self.num_sizes, tuple(self.chunk_head))

    def encode(self, images: dict, state):
        """images {key: [B, To, H, W, 3]}, state [B, To, D] or None -> cond [B, C]."""
        parts = []
        for key in sorted(images):
            x = images[key]
            b, to = x.shape[:2]
            feat = self.softmax(self.backbone(x.reshape((b * to,) + x.shape[2:])))
            parts.append(feat.reshape(b, to * feat.shape[-1]))
        if state is not None:
            parts.append(state.reshape(state.shape[0], -1))
        return jnp.concatenate(parts, axis=-1)

    def denoise(self, x, t, cond):
        return self.unet(x, t, cond)

    def size_logits(self, cond):
        """cond [B, C] -> chunk-size logits [B, num_sizes]."""
        return self.size_head(cond)

    def __call__(self, x, t, images, state):
        """-> (predicted noise [B, horizon, A], chunk-size logits [B, num_sizes] or None)."""
        cond = self.encode(images, state)
        return self.denoise(x, t, cond), (self.size_logits(cond) if self.num_sizes else None)


class DiffusionPolicy(Policy):
    fixed_noise = True  # the sampler starts from init_noise / noise_scale; init_noise_from warm-starts it

    def __init__(self, config, normalizer, action_size):
        validate(config)
        super().__init__(config, normalizer, action_size)
        self.net = _Net(self.action_size, tuple(config.down_dims), config.step_embed_dim, config.kernel,
                        config.groups, config.keypoints, dtype_of(config.dtype), len(self.sizes),
                        tuple(config.chunk_head), config.conv_impl)
        self.ac = schedule.alphas_cumprod(config.num_train_steps)

    def init(self, rng, batch):
        self.check_batch(batch)
        images, state = split_obs(self.normalizer, batch["obs"])
        x = jnp.zeros(batch["action"].shape, jnp.float32)
        return self.net.init(rng, x, jnp.zeros(x.shape[0], jnp.int32), images, state)

    def loss(self, params, batch, rng, train: bool = True, step=None):
        self.check_batch(batch)
        images, state = split_obs(self.normalizer, batch["obs"])
        x0 = self.normalizer.normalize("action", batch["action"])
        k_noise, k_t = jax.random.split(rng)
        noise = jax.random.normal(k_noise, x0.shape)
        t = jax.random.randint(k_t, (x0.shape[0],), 0, self.config.num_train_steps)
        pred, logits = self.net.apply(params, schedule.add_noise(self.ac, x0, noise, t), t, images, state)
        mse = jnp.mean(jnp.square(pred.astype(jnp.float32) - noise))
        return self.finish_loss(mse, {"mse": mse}, logits, batch)

    def timesteps(self):
        """The reverse-process steps, descending (DDIM: every T // K steps, from 0 up
        ("leading", diffusers' default) or from T - 1 down ("trailing"))."""
        n, k = self.config.num_train_steps, self.config.num_inference_steps
        if self.config.sampler == "ddpm":
            return jnp.arange(n - 1, -1, -1)
        offset = n // k - 1 if self.config.timestep_spacing == "trailing" else 0
        return jnp.arange(k - 1, -1, -1) * (n // k) + offset

    def init_noise_from(self, chunk: jax.Array, rng: jax.Array, noise_scale: float = 1.0):
        """A chunk [chunk_size, A] in env units -> (warm, noise), both [horizon, A] starting
        samples for `init_noise`: noise = noise_scale * N(0, I), and warm = the chunk
        (normalised; the obs_horizon - 1 past steps repeat its first action) diffused forward
        with that noise to the sampler's first timestep, q(x_t0 | x0). The reverse process
        expects a sample at that noise level; a clean chunk there is far off its distribution
        (warmstart scored 0.18 on Push-T that way, against 0.80 for vanilla closed loop)."""
        x = self.normalizer.normalize("action", chunk)
        x = jnp.concatenate([jnp.repeat(x[:1], self.obs_horizon - 1, axis=0), x], axis=0)
        noise = noise_scale * jax.random.normal(rng, x.shape)
        return schedule.add_noise(self.ac, x[None], noise[None], self.timesteps()[:1])[0], noise

    def sample_chunk(self, params, obs_history, rng, num_samples: int, *, init_noise=None, noise_scale=1.0,
                     with_past: bool = False, return_chunk_size: bool = False):
        """obs_history leaves [obs_horizon, ...] -> actions [num_samples, chunk_size, A], or with
        `with_past` the whole prediction [num_samples, horizon, A], whose first obs_horizon - 1
        steps are in the past (the reference's `action_pred`, which its BID and noise read).

        init_noise: [num_samples, horizon, A] starting sample x_T in normalised action units
        (default: noise_scale * N(0, I)); noise_scale also scales the DDPM step noise.
        return_chunk_size (policies with a chunk-size head): also K_t, int32 scalar.
        """
        self.check_sample_kw(init_noise, noise_scale, return_chunk_size)
        images, state = split_obs(self.normalizer, self._add_batch(obs_history))
        cond = self.net.apply(params, images, state, method=_Net.encode)
        k_t = (chunk_head.chosen_size(self.net.apply(params, cond, method=_Net.size_logits)[0], self.sizes)
               if return_chunk_size else None)
        cond = jnp.broadcast_to(cond, (num_samples,) + cond.shape[1:])
        shape = (num_samples, self.horizon, self.action_size)
        k0, k_steps = jax.random.split(rng)
        x = noise_scale * jax.random.normal(k0, shape) if init_noise is None else init_noise
        ts = self.timesteps()
        stride = self.config.num_train_steps // self.config.num_inference_steps
        clip = bool(self.config.clip_sample)

        def body(x, inp):
            t, key = inp
            eps = self.net.apply(params, x, jnp.full((num_samples,), t), cond, method=_Net.denoise)
            eps = eps.astype(jnp.float32)
            if self.config.sampler == "ddpm":
                x = schedule.ddpm_step(self.ac, x, eps, t, noise_scale * jax.random.normal(key, shape), clip)
            else:
                x = schedule.ddim_step(self.ac, x, eps, t, t - stride, clip)
            return x, None

        x, _ = jax.lax.scan(body, x, (ts, jax.random.split(k_steps, len(ts))))
        actions = self.normalizer.unnormalize("action", x)[:, 0 if with_past else self.past_steps:]
        return (actions, k_t) if return_chunk_size else actions
