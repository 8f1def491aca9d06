"""ACT (Zhao et al. 2023): a conditional VAE whose decoder is a DETR-style transformer that
predicts `chunk_size` actions from the current observation.

CVAE encoder (training only): transformer encoder over [CLS, state, a_1..a_k] -> CLS output ->
(mu, logvar) of a `latent_dim` latent z.
Policy: tokens [z, state] (+ per-camera ResNet-18 feature maps projected to d_model, with 2-D
sine positions) -> transformer encoder -> transformer decoder with `chunk_size` learned queries ->
linear head -> k actions. Loss: L1 over unpadded steps + kl_weight * KL(q(z|.) || N(0, I)).
Inference uses z = 0; `sample_chunk(num_samples > 1)` draws z from the prior so decoders like
BID get distinct candidates.

The "state" is every non-image observation leaf, normalised and concatenated (ALOHA state
observations: qpos, qvel and object pose; image observations: the joint positions).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from aloha_jax.policies.act.config import validate
from aloha_jax.policies.base import Policy, dtype_of, split_obs
from aloha_jax.policies.nets import chunk_head
from aloha_jax.policies.nets import transformer as tf
from aloha_jax.policies.nets.resnet import ResNet18, keep_frozen


class _Net(nn.Module):
    action_size: int
    chunk: int
    d: int
    heads: int
    ff: int
    enc_layers: int
    dec_layers: int
    cvae_layers: int
    latent: int
    dropout: float
    dtype: jnp.dtype
    num_sizes: int = 0
    chunk_head: tuple = (256,)
    attention_dropout: float = 0.0
    backbone_width: int = 64
    backbone_norm: str = "group"
    position_2d: str = "sine"
    layer_norm_eps: float = 1e-6

    def setup(self):
        d, dt = self.d, self.dtype
        self.cls = self.param("cls", nn.initializers.normal(0.02), (1, d))
        self.cvae_state = nn.Dense(d, dtype=dt)
        self.cvae_action = nn.Dense(d, dtype=dt)
        sizes = dict(dim=d, heads=self.heads, ff_dim=self.ff, dropout=self.dropout, dtype=dt,
                     attention_dropout=self.attention_dropout, layer_norm_eps=self.layer_norm_eps)
        self.cvae_encoder = tf.Encoder(**sizes, layers=self.cvae_layers)
        # PyTorch's default Linear init (uniform, variance 1/(3 fan_in)), as ACT's reference has:
        # with lecun-normal the initial posterior sits ~16 nats from the prior and the
        # kl_weight-10 term swamps the L1 term for the first thousands of steps.
        self.latent_head = nn.Dense(2 * self.latent, kernel_init=nn.initializers.variance_scaling(1 / 3, "fan_in", "uniform"))
        self.latent_in = nn.Dense(d, dtype=dt)
        self.state_in = nn.Dense(d, dtype=dt)
        self.extra_pos = self.param("extra_pos", nn.initializers.normal(0.02), (2, d))
        self.backbone = ResNet18(dt, self.backbone_width, self.backbone_norm)
        self.feat_proj = nn.Conv(d, (1, 1), dtype=dt)
        self.encoder = tf.Encoder(**sizes, layers=self.enc_layers)
        self.decoder = tf.Decoder(**sizes, layers=self.dec_layers)
        self.queries = self.param("queries", nn.initializers.normal(0.02), (self.chunk, d))
        self.head = nn.Dense(self.action_size)
        if self.num_sizes:
            self.size_head = chunk_head.ChunkSizeHead(self.num_sizes, self.chunk_head)

    def posterior(self, state, actions, is_pad, train):
        """state [B, D], actions [B, k, A] (normalised) -> mu, logvar [B, latent]."""
        b = state.shape[0]
        tokens = jnp.concatenate([jnp.broadcast_to(self.cls, (b, 1, self.d)).astype(self.dtype),
                                  self.cvae_state(state)[:, None], self.cvae_action(actions)], axis=1)
        pos = jnp.asarray(tf.sinusoidal(tokens.shape[1], self.d), self.dtype)
        # As ACT: padded actions (past the episode's end) are masked out of the attention.
        valid = jnp.concatenate([jnp.ones((b, 2), bool), ~is_pad], axis=1)
        out = self.cvae_encoder(tokens, pos, train, valid)[:, 0].astype(jnp.float32)
        mu, logvar = jnp.split(self.latent_head(out), 2, axis=-1)
        return mu, logvar

    def __call__(self, z, images: dict, state, train: bool = False):
        """z [B, latent], images {key: [B, H, W, 3]}, state [B, D] -> actions [B, k, A] (normalised),
        and chunk-size logits [B, num_sizes] (None without a chunk-size head)."""
        b = z.shape[0]
        tokens = [self.latent_in(z)[:, None], self.state_in(state)[:, None]]
        pos = [jnp.broadcast_to(self.extra_pos, (b, 2, self.d))]
        for key in sorted(images):
            f = self.feat_proj(self.backbone(images[key]))  # [B, h, w, d]
            _, h, w, _ = f.shape
            tokens.append(f.reshape(b, h * w, self.d))
            table = tf.sinusoidal_2d(h, w, self.d, normalize=self.position_2d == "sine_normalized")
            pos.append(jnp.broadcast_to(table, (b, h * w, self.d)))
        memory = jnp.concatenate([t.astype(self.dtype) for t in tokens], axis=1)
        memory_pos = jnp.concatenate(pos, axis=1).astype(self.dtype)
        memory = self.encoder(memory, memory_pos, train)
        query_pos = jnp.broadcast_to(self.queries, (b, self.chunk, self.d)).astype(self.dtype)
        out = self.decoder(jnp.zeros_like(query_pos), memory, query_pos, memory_pos, train)
        logits = self.size_head(jnp.mean(memory, axis=1)) if self.num_sizes else None
        return self.head(out.astype(jnp.float32)), logits


class ACTPolicy(Policy):
    def __init__(self, config, normalizer, action_size):
        validate(config)
        super().__init__(config, normalizer, action_size)
        self.net = _Net(self.action_size, config.horizon, config.d_model, config.heads, config.ff_dim,
                        config.enc_layers, config.dec_layers, config.cvae_layers, config.latent_dim,
                        config.dropout, dtype_of(config.dtype), len(self.sizes), tuple(config.chunk_head),
                        config.attention_dropout, config.backbone_width, config.backbone_norm,
                        config.position_2d, config.layer_norm_eps)

    def _inputs(self, obs):
        images, state = split_obs(self.normalizer, obs)
        if state is None:
            raise ValueError("ACT needs a non-image observation (joint state) besides any cameras")
        return {k: v[:, 0] for k, v in images.items()}, state[:, 0]

    def init(self, rng, batch):
        self.check_batch(batch)
        images, state = self._inputs(batch["obs"])
        actions = self.normalizer.normalize("action", batch["action"])
        k_params, k_drop = jax.random.split(rng)
        z = jnp.zeros((state.shape[0], self.config.latent_dim))
        params = self.net.init({"params": k_params, "dropout": k_drop}, z, images, state)
        post = self.net.init({"params": k_params, "dropout": k_drop}, state, actions, batch["action_is_pad"],
                             False, method=_Net.posterior)
        return {"params": {**params["params"], **post["params"]}}

    def loss(self, params, batch, rng, train: bool = True, step=None):
        self.check_batch(batch)
        images, state = self._inputs(batch["obs"])
        actions = self.normalizer.normalize("action", batch["action"])
        k_z, k_d1, k_d2 = jax.random.split(rng, 3)
        mu, logvar = self.net.apply(params, state, actions, batch["action_is_pad"], train,
                                    method=_Net.posterior, rngs={"dropout": k_d1})
        z = mu + jnp.exp(0.5 * logvar) * jax.random.normal(k_z, mu.shape)
        pred, logits = self.net.apply(params, z, images, state, train, rngs={"dropout": k_d2})
        valid = ~batch["action_is_pad"][..., None]
        l1 = jnp.mean(jnp.abs(pred - actions) * valid)  # ACT: padded steps count as zero error
        kl = jnp.mean(jnp.sum(-0.5 * (1 + logvar - mu ** 2 - jnp.exp(logvar)), axis=-1))
        return self.finish_loss(l1 + self.config.kl_weight * kl, {"l1": l1, "kl": kl}, logits, batch)

    def after_update(self, old, new, batch, step):
        """The backbone's frozen BatchNorm statistics (backbone_norm "frozen_batch") stay as they were."""
        return keep_frozen(old, new) if self.config.backbone_norm == "frozen_batch" else new

    def sample_chunk(self, params, obs_history, rng, num_samples: int, *, init_noise=None, noise_scale=1.0,
                     with_past: bool = False, return_chunk_size: bool = False):
        """obs_history leaves [1, ...] -> actions [num_samples, chunk_size, A]; z = 0 for one sample,
        z ~ N(0, I) for several. return_chunk_size (the adaptive variant): also K_t, int32 scalar,
        from the z = 0 pass. No past steps, so `with_past` changes nothing."""
        self.check_sample_kw(init_noise, noise_scale, return_chunk_size)
        images, state = self._inputs(self._add_batch(obs_history))
        z = jnp.zeros((num_samples, self.config.latent_dim))
        if num_samples > 1:
            z = jax.random.normal(rng, z.shape)
        images = {k: jnp.broadcast_to(v, (num_samples,) + v.shape[1:]) for k, v in images.items()}
        state = jnp.broadcast_to(state, (num_samples,) + state.shape[1:])
        pred, logits = self.net.apply(params, z, images, state, False)
        chunk = self.normalizer.unnormalize("action", pred)
        if not return_chunk_size:
            return chunk
        if num_samples > 1:  # K_t from the mean latent, as the single-sample prediction
            _, logits = self.net.apply(params, jnp.zeros_like(z[:1]), {k: v[:1] for k, v in images.items()},
                                       state[:1], False)
        return chunk, chunk_head.chosen_size(logits[0], self.sizes)
