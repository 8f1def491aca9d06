"""Diffusion Policy on Push-T, as released (`train_diffusion_unet_lowdim_workspace.yaml` with
`task=pusht_lowdim`): its 20-number observation (9 block keypoints + agent position), U-Net
256/512/1024, obs 2 / action 8 / prediction 16 steps, DDPM with 100 training steps, AdamW lr 1e-4,
betas (0.95, 0.999), weight decay 1e-6, cosine schedule with 500 warm-up steps, batch 256, the
EMA weights at evaluation.

    --config=experiments/configs/pusht_diffusion.py            keypoints (obs_type dp_keypoints)
    --config=experiments/configs/pusht_diffusion.py:state      agent + block pose (5-D)
    --config=experiments/configs/pusht_diffusion.py:keypoints  gym-pusht's 8 corners + agent (18-D)
    --config=experiments/configs/pusht_diffusion.py:image      96x96 pixels + agent position
    --config=experiments/configs/pusht_diffusion.py:small      the CPU-sized policy (U-Net 32/64/128),
                                  the recipe of the shipped pusht_dp (which adds :state)
    --config=experiments/configs/pusht_diffusion.py:runlocal   a minute on a 2-core CPU
    (options combine: ":image,runlocal")
Evaluation samples with DDIM 10 (the released policy samples DDPM 100: --config.policy.sampler=ddpm
--config.policy.num_inference_steps=100). Override anything with --config.key=value.
"""

from experiments.configs import common


def get_config(arg: str = ""):
    obs = {"state": "state", "keypoints": "keypoints", "image": "pixels_agent_pos"}
    opts = common.parse(arg, set(obs) | {"runlocal", "small"})
    named = sorted(opts & set(obs))
    if len(named) > 1:
        raise ValueError(f"options {named} each pick the observation: give one")
    obs_type = obs[named[0]] if named else "dp_keypoints"
    c = common.base("pusht", obs_type, f"workdir/demos/pusht_{obs_type}", "diffusion")
    p = c.policy
    p.obs_horizon, p.horizon, p.action_horizon = 2, 16, 8
    p.down_dims = (256, 512, 1024)
    p.sampler, p.num_inference_steps = "ddim", 10  # DDIM 10 steps: 10x cheaper than DDPM 100 at eval
    t = c.train
    t.batch_size = 256
    t.lr = 1e-4
    t.b1 = 0.95
    t.weight_decay = 1e-6
    t.warmup_steps = 500
    t.num_steps = 20_000
    t.ckpt_every = 2000
    t.log_every = 200
    t.steps_per_call = 20
    c.eval.episodes = 100
    if "small" in opts:  # U-Net 32/64/128, the largest whose BID sweep a 2-core CPU runs in minutes
        c.dataset = f"workdir/demos/pusht_{obs_type}_1000"
        p.down_dims = (32, 64, 128)
        p.step_embed_dim = 64
        t.num_steps, t.log_every, t.steps_per_call = 40_000, 500, 50
        t.keep_steps = (4000,)  # BID's weak policy: the early checkpoint
        t.b1 = 0.9  # what the shipped pusht_dp trained with
        c.eval.episodes = c.eval.batch_size = 200
    if "runlocal" in opts:
        c.dataset = f"workdir/demos/pusht_{obs_type}_small"
        p.down_dims = (32, 64, 128)
        p.step_embed_dim = 32
        t.batch_size, t.num_steps, t.warmup_steps = 32, 200, 20
        t.ckpt_every, t.log_every, t.steps_per_call = 100, 20, 10
        c.eval.episodes = c.eval.batch_size = 8
        c.eval.max_steps = 100
    return c
