"""VQ-BeT on Push-T with LeRobot's released settings (`configs/policy/vqbet.yaml`, its
`vqbet_pusht` training: 5 observed steps, 7 action query tokens, chunks of 5, residual VQ 2 x 16
codes of 256, GPT 8 layers / 8 heads / 512, VQ-VAE stage 20,000 steps, then Adam lr 1e-4 with
betas (0.95, 0.999), coupled L2 1e-6, 500 warm-up steps and cosine decay, gradient clip 10,
batch 64, no weight EMA) on the 20-number keypoint observation (9 block keypoints + agent
position). LeRobot's VQ-BeT reads a camera; this is its token layout with the state as the only
input feature (see aloha_jax.policies.vqbet.model).

    --config=experiments/configs/pusht_vqbet.py           the released sizes, 250,000 steps
    --config=experiments/configs/pusht_vqbet.py:small     a 2-core CPU size: GPT 4 x 4 x 128,
                                 VQ-VAE stage 5,000 steps, 30,000 steps in all (about an hour)
    --config=experiments/configs/pusht_vqbet.py:runlocal  a minute on a 2-core CPU
Evaluation samples codes at temperature 0.1 (BID: 0.5, experiments.sweep --config.policy_overrides=temperature=0.5) and
executes the whole chunk of 5 open loop. Override anything with --config.key=value.
"""

from experiments.configs import common


def get_config(arg: str = ""):
    opts = common.parse(arg, {"runlocal", "small"})
    c = common.base("pusht", "dp_keypoints", "workdir/demos/pusht_dp_keypoints", "vqbet")
    t = c.train
    t.batch_size = 64
    t.num_steps = 250_000
    t.lr = 1e-4
    t.b1, t.b2 = 0.95, 0.999
    t.weight_decay = 1e-6
    t.warmup_steps = 500
    t.grad_clip = 10.0
    t.ema_decay = 0.0  # LeRobot trains VQ-BeT without a weight EMA
    t.ckpt_every = 10_000
    t.log_every = 1000
    t.steps_per_call = 100
    t.keep_steps = (40_000,)  # BID's weak policy: an early checkpoint (the released one's step is not stated)
    c.eval.weights = "params"
    c.eval.episodes = c.eval.batch_size = 500
    if "small" in opts:
        c.dataset = "workdir/demos/pusht_dp_keypoints_1000"
        p = c.policy
        p.gpt_layers, p.gpt_heads, p.gpt_width, p.gpt_output_dim = 4, 4, 128, 128
        p.vq_steps = 5000
        t.num_steps, t.ckpt_every, t.log_every = 30_000, 2500, 500
        t.keep_steps = (10_000,)
        c.eval.episodes = c.eval.batch_size = 200
    if "runlocal" in opts:
        c.dataset = "workdir/demos/pusht_dp_keypoints_small"
        p = c.policy
        p.gpt_layers, p.gpt_heads, p.gpt_width, p.gpt_output_dim = 2, 2, 64, 64
        p.vq_dim, p.vq_hidden, p.vq_steps = 32, (64, 64), 100
        t.batch_size, t.num_steps, t.warmup_steps = 32, 200, 20
        t.ckpt_every, t.log_every, t.steps_per_call = 50, 20, 10
        t.keep_steps = (150,)
        c.eval.episodes = c.eval.batch_size = 8
        c.eval.max_steps = 100
    return c
