"""VQ-BeT's settings, defaults as LeRobot's Push-T configuration (`configs/policy/vqbet.yaml`,
the one its released `vqbet_pusht` checkpoint was trained with; the modeling code of
`policies/vqbet/modeling_vqbet.py`).

    obs_horizon            observation steps the GPT sees (n_obs_steps: 5)
    action_pred_tokens     action query tokens after the observations (n_action_pred_token: 7)
    chunk_size             actions per code, i.e. per VQ-VAE chunk (action_chunk_size: 5)
    horizon                actions per training window: obs_horizon + action_pred_tokens +
                           chunk_size - 2 (15), from the first observed step; each of the
                           obs_horizon + action_pred_tokens - 1 query tokens predicts the chunk
                           starting at its step
    action_horizon         actions an open-loop decoder executes per chunk (the whole chunk, 5,
                           as LeRobot's rollout)
    vq_layers, vq_codes    residual quantiser layers and codes per layer (2, 16)
    vq_dim                 the VQ-VAE latent and code width (vqvae_embedding_dim: 256)
    vq_hidden              its encoder / decoder MLP widths (vqvae_enc_hidden_dim: 128, twice)
    vq_steps               first-stage steps (VQ-VAE only), after which it is frozen and the GPT
                           trains (n_vqvae_training_steps: 20000)
    vq_lr, vq_weight_decay the VQ-VAE's Adam (1e-3, coupled L2 1e-4); the GPT stage's Adam is the
                           train config's lr, b1, b2, weight_decay (coupled L2 on the weights),
                           warmup_steps and grad_clip (experiments/configs/pusht_vqbet.py sets the
                           released 1e-4, 0.95, 0.999, 1e-6, 500 and 10)
    gpt_layers, gpt_heads, gpt_width, gpt_dropout   the causal GPT (8, 8, 512, 0.1)
    gpt_block_size         its largest context (500)
    gpt_output_dim         its output width, read by the heads (512)
    primary_weight, secondary_weight   focal-loss weights of the two code layers (5.0, 0.5)
    focal_gamma            the focal loss's gamma (2.0)
    offset_weight          weight of the offset's L1 loss (10000.0)
    temperature            softmax temperature of code sampling, in training and at rollout
                           (bet_softmax_temperature: 0.1; BID samples at 0.5; 0: the most likely code)
    dtype                  compute dtype of the GPT, "float32" or "bfloat16"
    norm_mode              "minmax" (state and action to [-1, 1], as LeRobot)

LeRobot's `sequentially_select` (False for Push-T: both codes drawn at once) is not ported.
"""

from __future__ import annotations

import ml_collections


def default_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "vqbet"
    c.obs_horizon = 5
    c.action_pred_tokens = 7
    c.chunk_size = 5
    c.horizon = 15
    c.action_horizon = 5
    c.vq_layers = 2
    c.vq_codes = 16
    c.vq_dim = 256
    c.vq_hidden = (128, 128)
    c.vq_steps = 20000
    c.vq_lr = 1e-3
    c.vq_weight_decay = 1e-4
    c.gpt_layers = 8
    c.gpt_heads = 8
    c.gpt_width = 512
    c.gpt_dropout = 0.1
    c.gpt_block_size = 500
    c.gpt_output_dim = 512
    c.primary_weight = 5.0
    c.secondary_weight = 0.5
    c.focal_gamma = 2.0
    c.offset_weight = 10000.0
    c.temperature = 0.1
    c.dtype = "float32"
    c.norm_mode = "minmax"
    return c


def tokens(c: ml_collections.ConfigDict) -> int:
    """The GPT's sequence length with state observations: a state token and a query token per
    observed step, then action_pred_tokens - 1 further query tokens."""
    return 2 * c.obs_horizon + c.action_pred_tokens - 1


def validate(c: ml_collections.ConfigDict) -> None:
    """Raises ValueError, quoting the values, where fields contradict each other."""
    if c.obs_horizon < 1 or c.action_pred_tokens < 1 or c.chunk_size < 1:
        raise ValueError(f"vqbet obs_horizon {c.obs_horizon}, action_pred_tokens {c.action_pred_tokens} and chunk_size "
                         f"{c.chunk_size} must be >= 1")
    need = c.obs_horizon + c.action_pred_tokens + c.chunk_size - 2
    if c.horizon != need:
        raise ValueError(f"vqbet horizon {c.horizon} must be obs_horizon + action_pred_tokens + chunk_size - 2 = {need}")
    if not 1 <= c.action_horizon <= c.chunk_size:
        raise ValueError(f"vqbet action_horizon {c.action_horizon} must be in [1, chunk_size = {c.chunk_size}]")
    if tokens(c) > c.gpt_block_size:
        raise ValueError(f"vqbet: {tokens(c)} tokens ({c.obs_horizon} observation steps, {c.action_pred_tokens} action "
                         f"query tokens) exceed gpt_block_size {c.gpt_block_size}")
    if c.gpt_width % c.gpt_heads:
        raise ValueError(f"vqbet gpt_width {c.gpt_width} must be divisible by gpt_heads {c.gpt_heads}")
    if c.vq_layers < 1 or c.vq_codes < 2:
        raise ValueError(f"vqbet needs vq_layers >= 1 and vq_codes >= 2, got {c.vq_layers}, {c.vq_codes}")
    if c.vq_steps < 1:
        raise ValueError(f"vqbet vq_steps {c.vq_steps} must be >= 1 (the VQ-VAE trains first)")
    if c.temperature < 0:
        raise ValueError(f"vqbet temperature must be >= 0 (0: the most likely code), got {c.temperature}")
