"""ACT's settings (Zhao et al. 2023), defaults as the released code has them.

    name               "act"
    obs_horizon        observations the policy conditions on: 1 (the current one)
    horizon            chunk size k: actions predicted per call (ACT: 100)
    action_horizon     actions an open-loop decoder executes per chunk (default: all k)
    d_model, heads, ff_dim       transformer width, attention heads, feed-forward width
    enc_layers, dec_layers       policy encoder / decoder layers (ACT: 4 / 1, see below)
    cvae_layers        layers of the CVAE's encoder over [CLS, state, actions] (ACT: 4)
    latent_dim         size of the CVAE latent z (ACT: 32)
    dropout            on residual branches and feed-forward layers (ACT: 0.1)
    attention_dropout  on attention weights, per example and head as torch does (ACT: 0.1)
    kl_weight          weight of KL(q(z | .) || N(0, I)) beside the L1 loss (ACT: 10)
    dtype              compute dtype, "float32" or "bfloat16" (parameters stay float32)
    norm_mode          normalisation of observations and actions: "meanstd" (ACT's)
    chunk_sizes        the adaptive-chunking variant (Wen et al. 2026): chunk sizes of a
                       chunk-size head on the encoder's output (mean over its tokens); () = ACT
    chunk_head         hidden widths of that head
    ce_weight          weight of its cross-entropy (the paper's lambda)
    backbone_width     the camera ResNet-18's first-stage width (64: ResNet-18)
    backbone_norm      its norm: "group" (GroupNorm, trained from scratch) or "frozen_batch"
                       (BatchNorm at fixed statistics, the released ACT's with its pretrained
                       backbone; for imported weights)
    position_2d        the image tokens' 2-D sine positions: "sine" (raw positions 0..n-1) or
                       "sine_normalized" (DETR's normalize=True, positions scaled to (0, 2 pi],
                       as the released ACT and LeRobot build them)
    layer_norm_eps     the transformer's LayerNorm epsilon (torch's, the released ACT's: 1e-5)

Three defaults are not the released code's, and are kept so that runs trained with them load
as they were: position_2d "sine" (the released: "sine_normalized"), layer_norm_eps 1e-6
(released 1e-5) and backbone_norm "group" (no pretrained backbone can be fetched here). A
LeRobot import sets the released values (experiments.import_policy).
"""

from __future__ import annotations

import ml_collections


def default_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "act"
    c.obs_horizon = 1
    c.horizon = 100
    c.action_horizon = 100
    c.d_model = 512
    c.heads = 8
    c.ff_dim = 3200
    c.enc_layers = 4
    # The released ACT builds 7 decoder layers but feeds the action head the first one's
    # (normed) output, `hs[0]` of the intermediate outputs, so the 6 after it never reach the
    # loss; LeRobot sets 1. dec_layers = 7 is the stack the paper describes (an option).
    c.dec_layers = 1
    c.cvae_layers = 4
    c.latent_dim = 32
    c.dropout = 0.1
    c.attention_dropout = 0.1
    c.kl_weight = 10.0
    c.dtype = "float32"
    c.norm_mode = "meanstd"
    c.chunk_sizes = ()
    c.chunk_head = (256,)
    c.ce_weight = 1.0
    # Camera backbone: ResNet-18 (GroupNorm, trained from scratch) with this first-stage width;
    # 64 is ResNet-18, a smaller width an option for CPU-sized runs.
    c.backbone_width = 64
    c.backbone_norm = "group"
    c.position_2d = "sine"
    c.layer_norm_eps = 1e-6
    return c


POSITIONS_2D = ("sine", "sine_normalized")


def validate(c: ml_collections.ConfigDict) -> None:
    """Raises ValueError, quoting the values, where fields contradict each other."""
    from aloha_jax.policies.nets.resnet import NORMS

    if c.backbone_norm not in NORMS:
        raise ValueError(f"act backbone_norm {c.backbone_norm!r}; valid: {list(NORMS)}")
    if c.position_2d not in POSITIONS_2D:
        raise ValueError(f"act position_2d {c.position_2d!r}; valid: {list(POSITIONS_2D)}")
    if not c.layer_norm_eps > 0:
        raise ValueError(f"act layer_norm_eps {c.layer_norm_eps} must be > 0")
    widths = [k * c.backbone_width for k in (1, 2, 4, 8)]
    if c.backbone_width < 1 or (c.backbone_norm == "group" and any(w % max(1, w // 16) for w in widths)):
        raise ValueError(f"act backbone_width {c.backbone_width}: stage widths {widths} do not divide into "
                         "GroupNorm's groups (channels // 16 of them); e.g. 16, 32 or 64 (ResNet-18)")
    if c.obs_horizon != 1:
        raise ValueError(f"ACT conditions on the current observation only: obs_horizon must be 1, got {c.obs_horizon}")
    if not 1 <= c.action_horizon <= c.horizon:
        raise ValueError(f"act action_horizon {c.action_horizon} must be in [1, horizon = {c.horizon}]")
