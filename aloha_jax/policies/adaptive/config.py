"""The adaptive-chunking policy's settings (Wen et al. 2026): a shared encoder, an action head
for K_max steps and a chunk-size head. Training settings (AdamW 3e-4, weight decay 0.1, batch
64) live in the experiment config.

    name           "adaptive"
    obs_horizon    1 (the current observation)
    horizon        K_max: actions predicted per call (30)
    action_horizon what a plain open-loop decoder executes per chunk; the gate executes K_t
    chunk_sizes    the classes of the chunk-size head ({5, 10, ..., 30})
    ce_weight      lambda, the weight of the head's cross-entropy beside the action MSE (1)
    embed_dim      width of the shared embedding (768)
    state_hidden   MLP widths of the state encoder
    action_head    MLP widths of the action head (the paper: 512, 256)
    chunk_head     hidden widths of the chunk-size head
    activation     between the MLP layers: "relu" (the paper's) or "gelu"
    vit_patch, vit_dim, vit_layers, vit_heads, vit_ff
                   the ViT over the channel-stacked camera views (ViT-Base: 16, 768, 12, 12,
                   3072; trained from scratch)
    dropout        in the ViT
    dtype          compute dtype, "float32" or "bfloat16"
    norm_mode      "meanstd"
"""

from __future__ import annotations

import ml_collections


def default_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.name = "adaptive"
    c.obs_horizon = 1
    c.horizon = 30
    c.action_horizon = 30
    c.chunk_sizes = (5, 10, 15, 20, 25, 30)
    c.ce_weight = 1.0
    c.embed_dim = 768
    c.state_hidden = (512,)
    c.action_head = (512, 256)
    c.chunk_head = (256,)
    c.activation = "relu"
    # ViT-Base (the paper's encoder; its D = 768 feeds both heads), trained from scratch here
    # where the paper starts from pre-trained weights
    c.vit_patch = 16
    c.vit_dim = 768
    c.vit_layers = 12
    c.vit_heads = 12
    c.vit_ff = 3072
    c.dropout = 0.0
    c.dtype = "float32"
    c.norm_mode = "meanstd"
    return c


ACTIVATIONS = ("relu", "gelu")


def validate(c: ml_collections.ConfigDict) -> None:
    """Raises ValueError, quoting the values, where fields contradict each other."""
    if c.activation not in ACTIVATIONS:
        raise ValueError(f"unknown adaptive activation {c.activation!r}; valid: {list(ACTIVATIONS)}")
    if c.obs_horizon != 1:
        raise ValueError(f"the adaptive policy conditions on the current observation: obs_horizon must be 1, "
                         f"got {c.obs_horizon}")
    if not c.chunk_sizes:
        raise ValueError("the adaptive policy needs chunk_sizes (the classes of its chunk-size head)")
    if c.vit_dim % c.vit_heads:
        raise ValueError(f"adaptive vit_dim {c.vit_dim} must be a multiple of vit_heads {c.vit_heads}")
