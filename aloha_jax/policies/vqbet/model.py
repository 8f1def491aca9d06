"""VQ-BeT (Lee et al. 2024) as a policy: the residual VQ-VAE over action chunks (`vqvae`, `rvq`)
trained first, then a causal GPT (`gpt`) over the observation history and action query tokens,
with code and offset heads, as LeRobot's `VQBeTModel` / `VQBeTHead`.

Tokens (state observations; LeRobot's layout with the state as the only input feature): per
observed step a projected state token and the learned query token A_Q, then action_pred_tokens - 1
more A_Q; T = obs_horizon + action_pred_tokens - 1 query positions are read. Query position i
predicts the chunk of `chunk_size` actions starting at window step i: per code layer, logits over
the codes and an offset chunk per code. A prediction samples one code per layer at
`temperature`, decodes the sum of their vectors with the frozen VQ-VAE decoder and adds the
sampled codes' offsets. Only the current step's query (i = obs_horizon - 1) acts at rollout.

Training, in the project's trainer, in two stages by the optimiser step: for `vq_steps` steps the
VQ-VAE alone (L1 + 5 x commitment over every chunk of the window; the codebooks by EMA after each
step, `after_update`), then the GPT, projector, query token and heads alone (5 x focal loss of
the primary code + 0.5 x of the secondary, against the frozen VQ-VAE's codes of the target chunks,
+ 10000 x L1 of the predicted chunks, whose codes are sampled at `temperature`). Each stage's
parameters have their own Adam (`optimizer`), masked outside their stage, as the reference's
frozen parameters get no updates.

params: {"params": flax variables, "codebooks": the rvq state (updated by EMA, not gradients)}.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from aloha_jax.data.normalize import is_image
from aloha_jax.policies.base import Policy, dtype_of, split_obs
from aloha_jax.policies.nets.linear import TorchLinear
from aloha_jax.policies.vqbet import gpt, rvq, vqvae
from aloha_jax.policies.vqbet.config import validate


class _Net(nn.Module):
    action_size: int
    chunk: int
    obs_horizon: int
    vq_layers: int
    vq_codes: int
    vq_dim: int
    vq_hidden: tuple
    gpt_layers: int
    gpt_heads: int
    gpt_width: int
    gpt_out: int
    block_size: int
    dropout: float
    dtype: jnp.dtype

    def setup(self):
        self.vqvae = vqvae.VQVAE(self.chunk, self.action_size, self.vq_dim, self.vq_hidden)
        self.state_proj = TorchLinear(self.gpt_width, dtype=self.dtype)
        self.action_token = self.param("action_token", nn.initializers.normal(1.0), (self.gpt_width,))
        self.gpt = gpt.GPT(self.gpt_width, self.gpt_heads, self.gpt_layers, self.gpt_out, self.block_size,
                           self.dropout, self.dtype)
        self.bin_head = TorchLinear(self.vq_layers * self.vq_codes)
        self.offset_head = TorchLinear(self.vq_layers * self.vq_codes * self.chunk * self.action_size)

    def features(self, state, queries: int, train: bool = False):
        """state [B, To, D] -> query features [B, To + queries - 1, out]."""
        b, to = state.shape[:2]
        q = jnp.broadcast_to(self.action_token.astype(self.dtype), (b, to, self.gpt_width))
        obs = jnp.stack([self.state_proj(state), q], axis=2).reshape(b, 2 * to, self.gpt_width)
        future = jnp.broadcast_to(self.action_token.astype(self.dtype), (b, queries - 1, self.gpt_width))
        x = self.gpt(jnp.concatenate([obs, future], axis=1), train)
        return jnp.concatenate([x[:, 1:2 * to:2], x[:, 2 * to:]], axis=1)

    def heads(self, x):
        """features [..., out] -> (code logits [..., L, K], offsets [..., L, K, chunk, A])."""
        lead = x.shape[:-1]
        logits = self.bin_head(x).reshape(lead + (self.vq_layers, self.vq_codes))
        offsets = self.offset_head(x).reshape(lead + (self.vq_layers, self.vq_codes, self.chunk, self.action_size))
        return logits, offsets

    def decode(self, z):
        return self.vqvae.decode(z)

    def encode(self, chunks):
        return self.vqvae.encode(chunks)

    def __call__(self, state, queries: int):
        x = self.features(state, queries)
        return self.heads(x), self.vqvae(jnp.zeros((1, self.chunk, self.action_size)))


class VQBeTPolicy(Policy):
    def __init__(self, config, normalizer, action_size):
        validate(config)
        super().__init__(config, normalizer, action_size)
        c = config
        self.queries = int(c.action_pred_tokens)
        self.net = _Net(self.action_size, c.chunk_size, c.obs_horizon, c.vq_layers, c.vq_codes, c.vq_dim,
                        tuple(c.vq_hidden), c.gpt_layers, c.gpt_heads, c.gpt_width, c.gpt_output_dim,
                        c.gpt_block_size, c.gpt_dropout, dtype_of(c.dtype))
        self.vqvae = vqvae.VQVAE(c.chunk_size, self.action_size, c.vq_dim, tuple(c.vq_hidden))  # the net's, alone
        t = np.arange(c.obs_horizon + c.action_pred_tokens - 1)
        self.targets = t[:, None] + np.arange(c.chunk_size)[None]  # [T, chunk]: window steps per query

    @property
    def chunk_size(self) -> int:
        return int(self.config.chunk_size)

    @property
    def past_steps(self) -> int:
        return 0

    def _state(self, obs):
        if any(is_image(x) for x in jax.tree.leaves(obs)):
            raise ValueError("vqbet takes state observations only (e.g. obs_type dp_keypoints); LeRobot's camera "
                             "encoder is not ported")
        return split_obs(self.normalizer, obs)[1]

    def _chunks(self, batch):
        """The window's target chunks, normalised, query-major within each window: [B * T, chunk, A]."""
        chunks = self.normalizer.normalize("action", batch["action"])[:, self.targets]
        return chunks.reshape((-1,) + chunks.shape[2:])

    def init(self, rng, batch):
        self.check_batch(batch)
        k_net, k_book = jax.random.split(rng)
        params = self.net.init(k_net, self._state(batch["obs"]), self.queries)
        c = self.config
        return {"params": params["params"], "codebooks": rvq.init(k_book, c.vq_layers, c.vq_codes, c.vq_dim)}

    # ---- training ----

    def loss(self, params, batch, rng, train: bool = True, step=None):
        """Stage 1 (step < vq_steps) the VQ-VAE's loss, else the GPT's; step None: the GPT's.
        Both stages report every metric (0 where a stage has none)."""
        self.check_batch(batch)
        if step is None:
            return self._gpt_loss(params, batch, rng, train)
        return jax.lax.cond(step < self.config.vq_steps, lambda: self._vq_loss(params, batch),
                            lambda: self._gpt_loss(params, batch, rng, train))

    def _metrics(self, loss, **given):
        names = ("recon_l1", "commitment", "focal_primary", "focal_secondary", "offset_l1")
        return loss, {"loss": loss, **{n: given.get(n, jnp.zeros(())) for n in names}}

    def _vq_loss(self, params, batch):
        chunks = self._chunks(batch)
        books = jax.lax.stop_gradient(params["codebooks"])  # moved by EMA alone, as the reference's buffers
        total, (_, _, m) = vqvae.loss(self.vqvae, {"params": params["params"]["vqvae"]}, books, chunks)
        return self._metrics(total, recon_l1=m["recon_l1"], commitment=m["commitment"])

    def _gpt_loss(self, params, batch, rng, train):
        c = self.config
        chunks = self._chunks(batch)  # [B * T, W, A]
        frozen = jax.lax.stop_gradient(params)
        z = self.net.apply({"params": frozen["params"]}, chunks, method=_Net.encode)
        target, _, _ = rvq.quantize(frozen["codebooks"], z)  # [B * T, L]
        k_drop, k_code = jax.random.split(rng)
        x = self.net.apply({"params": params["params"]}, self._state(batch["obs"]), self.queries, train,
                           method=_Net.features, rngs={"dropout": k_drop})
        logits, offsets = self.net.apply({"params": params["params"]}, x, method=_Net.heads)
        logits, offsets = logits.reshape((-1,) + logits.shape[2:]), offsets.reshape((-1,) + offsets.shape[2:])
        pred = self._predict(params, logits, offsets, k_code)
        focal = [gpt.focal_loss(logits[:, l], target[:, l], c.focal_gamma) for l in range(c.vq_layers)]
        offset_l1 = jnp.mean(jnp.abs(pred - chunks))
        weights = [c.primary_weight] + [c.secondary_weight] * (c.vq_layers - 1)
        total = sum(w * f for w, f in zip(weights, focal)) + c.offset_weight * offset_l1
        return self._metrics(total, focal_primary=focal[0], focal_secondary=sum(focal[1:], jnp.zeros(())),
                             offset_l1=offset_l1)

    def _predict(self, params, logits, offsets, rng):
        """logits [N, L, K], offsets [N, L, K, W, A] -> chunks [N, W, A] (normalised): codes drawn
        at `temperature`, the frozen decoder's chunk of their summed vectors + their offsets."""
        codes = gpt.sample_codes(rng, logits, self.config.temperature)  # [N, L]
        picked = jnp.take_along_axis(offsets, codes[:, :, None, None, None], axis=2)[:, :, 0]  # [N, L, W, A]
        frozen = jax.lax.stop_gradient(params)
        decoded = self.net.apply({"params": frozen["params"]}, rvq.decode(frozen["codebooks"], codes),
                                 method=_Net.decode)
        return decoded + picked.sum(1)

    def after_update(self, old, new, batch, step):
        """Stage 1: the codebooks move by EMA towards the batch's residuals under the parameters
        the step's loss saw (the reference's order); stage 2 leaves them frozen."""
        def ema():
            z = self.net.apply({"params": old["params"]}, self._chunks(batch), method=_Net.encode)
            codes, _, residuals = rvq.quantize(old["codebooks"], z)
            return rvq.ema_update(old["codebooks"], residuals, codes)

        return {**new, "codebooks": jax.lax.cond(step < self.config.vq_steps, ema, lambda: old["codebooks"])}

    def optimizer(self, train_config):
        """-> (tx, lr(step)): the VQ-VAE's Adam (vq_lr, coupled L2 vq_weight_decay) for the first
        vq_steps steps, then the GPT stage's (train lr: warm-up then cosine, counted from the
        stage's start with the whole run's length as the reference's scheduler; coupled L2
        weight_decay on every weight but the GPT's biases, LayerNorms and positions), both under
        one gradient-norm clip; the codebooks get no gradient updates."""
        c, t = self.config, train_config
        if t.final_lr_fraction:
            raise ValueError(f"train.final_lr_fraction ({t.final_lr_fraction}) must be 0 for vqbet: its GPT stage "
                             "decays as the reference's cosine")
        if t.num_steps <= c.vq_steps:
            raise ValueError(f"train.num_steps ({t.num_steps}) must exceed policy.vq_steps ({c.vq_steps}): the GPT "
                             "trains after the VQ-VAE")
        warmup = max(int(t.warmup_steps), 1)
        gpt_lr = optax.join_schedules([optax.linear_schedule(0.0, t.lr, warmup),
                                       optax.cosine_decay_schedule(t.lr, max(int(t.num_steps) - warmup, 1))], [warmup])
        vq = vqvae.optimizer(c.vq_lr, c.vq_weight_decay, t.b1, t.b2)
        second = optax.chain(optax.add_decayed_weights(t.weight_decay, mask=_decays),
                             optax.adam(gpt_lr, b1=t.b1, b2=t.b2))
        tx = optax.chain(optax.clip_by_global_norm(t.grad_clip), optax.multi_transform({
            "vq": optax.transforms.conditionally_mask(vq, lambda n: n < c.vq_steps),
            "gpt": optax.transforms.conditionally_mask(second, lambda n: n >= c.vq_steps),
            "frozen": optax.set_to_zero()}, _labels))
        lr = lambda step: jnp.where(step < c.vq_steps, c.vq_lr, gpt_lr(jnp.maximum(step - c.vq_steps, 0)))
        return tx, lr

    # ---- sampling ----

    def sample_chunk(self, params, obs_history, rng, num_samples: int, *, init_noise=None, noise_scale=1.0,
                     with_past: bool = False, return_chunk_size: bool = False):
        """obs_history leaves [obs_horizon, ...] -> actions [num_samples, chunk_size, A]: the
        current query's codes drawn num_samples times at `temperature` (the GPT runs once; with
        dropout off it gives every sample the same features, as the reference's repeated batch).
        No past steps (`with_past` changes nothing); a chunk-size head is not ported."""
        self.check_sample_kw(init_noise, noise_scale, return_chunk_size)
        state = self._state(self._add_batch(obs_history))
        x = self.net.apply({"params": params["params"]}, state, self.queries, method=_Net.features)
        logits, offsets = self.net.apply({"params": params["params"]}, x[:, self.obs_horizon - 1], method=_Net.heads)
        n = (num_samples,)
        chunk = self._predict(params, jnp.broadcast_to(logits, n + logits.shape[1:]),
                              jnp.broadcast_to(offsets, n + offsets.shape[1:]), rng)
        return self.normalizer.unnormalize("action", chunk)


def _path_names(path) -> list[str]:
    return [str(getattr(k, "key", getattr(k, "name", k))) for k in path]


def _labels(params):
    """Each leaf's optimiser group: "frozen" (codebooks), "vq" (the VQ-VAE) or "gpt" (the rest)."""
    def label(path, _):
        names = _path_names(path)
        return "frozen" if names[0] == "codebooks" else "vq" if "vqvae" in names else "gpt"
    return jax.tree_util.tree_map_with_path(label, params)


def _decays(params):
    """Whether a leaf takes weight decay: all but the GPT's biases, LayerNorm parameters and
    positions (the reference's no-decay group)."""
    def decays(path, _):
        names = _path_names(path)
        return not ("gpt" in names and (names[-1] in ("bias", "scale", "wpe") or any("LayerNorm" in n for n in names)))
    return jax.tree_util.tree_map_with_path(decays, params)
