"""Adaptive action chunking (Wen et al. 2026): chunk-size head + gate.

    --config=experiments/configs/adaptive.py:transport_place        the MLP/ViT adaptive policy
    --config=experiments/configs/adaptive.py:transport_place,act    the chunk-size head on ACT
    --config=experiments/configs/adaptive.py:flip_handover          the paper's second task
    --config=experiments/configs/adaptive.py:pusht                  Push-T (state)
    --config=experiments/configs/adaptive.py:pusht,diffusion        the head on a Diffusion Policy (multimodal)
    (add ",image" for camera observations through the ViT: on ALOHA the paper's top and two wrist
    cameras at 224 x 224, stacked on channels; ",runlocal" for a CPU minute)
The paper's training settings: AdamW, lr 3e-4, weight decay 0.1, batch 64, lambda 1. Labels:
`aloha_jax.data.chunk_labels` (config `chunk_labels`, computed from the demos when training starts).
"""

from aloha_jax.data import chunk_labels
from experiments.configs import common

TASKS = {"transfer_cube", "insertion", "transport_place", "flip_handover", "pusht"}
CAMERAS = ("top", "left_wrist", "right_wrist")


def get_config(arg: str = "transport_place"):
    opts = common.parse(arg, TASKS | {"act", "diffusion", "image", "runlocal"})
    tasks = opts & TASKS
    if len(tasks) != 1:
        raise ValueError(f"name exactly one task of {sorted(TASKS)}, got {sorted(tasks)}")
    task = tasks.pop()
    env = task if task == "pusht" else f"aloha_{task}"
    # ALOHA: joint positions + object pose, no velocities (a state policy fed qvel goes unstable
    # in closed loop: envs/aloha/base.py); Push-T: the agent and block pose; or pixels
    obs_type = "pixels_agent_pos" if "image" in opts else ("state" if task == "pusht" else "qpos_object")
    if {"act", "diffusion"} <= opts:
        raise ValueError("options 'act' and 'diffusion' each pick the policy: give one")
    backbone = "act" if "act" in opts else ("diffusion" if "diffusion" in opts else "adaptive")
    c = common.base(env, obs_type, f"workdir/demos/{env}" + ("" if obs_type == "state" else f"_{obs_type}"), backbone)
    if "image" in opts and task != "pusht":  # the paper's views: a global camera and both wrists at 224 x 224
        c.env_config = f"cameras={CAMERAS};image_size=(224,224)"
    p = c.policy
    p.chunk_sizes = chunk_labels.DEFAULT_SIZES
    if "act" in opts:  # ACT's defaults, a chunk long enough for the fixed-chunk baselines (10/30/50)
        p.horizon = p.action_horizon = 50
        if "image" not in opts:  # state observations: no dropout, as act_aloha.py (its comment says why)
            p.dropout = p.attention_dropout = 0.0
    if backbone == "diffusion":  # pusht_diffusion.py's recipe, a horizon that holds K_max = 30 (32 - 1 past step)
        p.obs_horizon, p.horizon, p.action_horizon = 2, 32, 8
        p.down_dims, p.sampler, p.num_inference_steps = (64, 128, 256), "ddim", 10
    c.chunk_labels = chunk_labels.default_config(env)
    c.chunk_labels.sizes = p.chunk_sizes
    t = c.train
    t.batch_size, t.lr, t.weight_decay = 64, 3e-4, 0.1
    t.warmup_steps, t.num_steps = 500, 20_000
    if backbone != "diffusion":  # Diffusion Policy evaluates its EMA weights (below)
        t.ema_decay = 0.0
    t.ckpt_every, t.log_every, t.steps_per_call = 2000, 200, 20
    if "act" in opts:
        t.lr, t.weight_decay, t.grad_clip = 8e-5, 1e-4, 10.0  # ACT's (batch-scaled) settings
    c.eval.weights = "params"
    if backbone == "diffusion":  # Chi et al.'s: batch 256, lr 1e-4, EMA weights at evaluation
        t.batch_size, t.lr, t.weight_decay = 256, 1e-4, 1e-6
        c.eval.weights = "ema"
    c.eval.decoder = "adaptive"
    if "runlocal" in opts:
        c.dataset = c.dataset + "_small"
        if backbone == "diffusion":
            p.down_dims, p.step_embed_dim = (32, 64, 128), 32
            p.chunk_head = (32,)
        elif "act" in opts:
            p.d_model, p.ff_dim, p.heads = 64, 128, 4
            p.enc_layers, p.dec_layers, p.cvae_layers = 1, 1, 1
        else:
            p.embed_dim, p.state_hidden, p.action_head, p.chunk_head = 64, (64,), (64,), (32,)
            p.vit_dim, p.vit_layers, p.vit_heads, p.vit_ff = 32, 1, 4, 64
        if "image" in opts and task != "pusht":
            c.env_config = f"cameras={CAMERAS};image_size=(32,32)"
            p.vit_patch = 8
        t.batch_size, t.num_steps, t.warmup_steps = 16, 100, 10
        t.ckpt_every, t.log_every, t.steps_per_call = 50, 10, 10
        c.eval.episodes = c.eval.batch_size = 4
        c.eval.max_steps = 100
    return c
