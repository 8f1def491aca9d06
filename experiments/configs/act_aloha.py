"""ACT on the ALOHA tasks, observations `qpos_object` (joint positions and object pose, no
velocities: ACT's proprioception; see envs/aloha/base.py for why qvel is left out), or camera
images as the released code trains its simulated tasks.

    --config=experiments/configs/act_aloha.py:transfer_cube     (or insertion, transport_place)
    --config=experiments/configs/act_aloha.py:transfer_cube,image   the released setting: the top
                                  camera at 480 x 640 + joint positions, 40 of the 50 episodes
                                  (the released 0.8 train split), batch 8, lr 1e-5 (constant),
                                  weight decay 1e-4, dropout 0.1, 2000 epochs (10,000 steps)
    --config=experiments/configs/act_aloha.py:transfer_cube,runlocal
Released defaults (d 512, 8 heads, FF 3200, 4 encoder layers, 1 decoder layer as the released
code uses it, latent 32, kl 10, chunk 100) except where noted; the state results pages'
paper-size runs set `--config.policy.dec_layers=7`.
"""

from experiments.configs import common

TASKS = {"transfer_cube", "insertion", "transport_place"}


def get_config(arg: str = "transfer_cube"):
    opts = common.parse(arg, TASKS | {"image", "runlocal"})
    tasks = opts & TASKS
    if len(tasks) != 1:
        raise ValueError(f"name exactly one task of {sorted(TASKS)}, got {sorted(tasks)}")
    task = tasks.pop()
    c = common.base(f"aloha_{task}", "qpos_object", f"workdir/demos/aloha_{task}_qpos_object", "act")
    t = c.train
    t.batch_size = 64  # the paper's 8 under-uses a GPU; lr scaled with it (1e-5 x 8)
    t.lr = 8e-5
    t.weight_decay = 1e-4
    t.warmup_steps = 500
    t.grad_clip = 10.0
    t.ema_decay = 0.0  # ACT evaluates the raw weights
    t.num_steps = 20_000
    t.ckpt_every = 2000
    t.log_every = 200
    t.steps_per_call = 20
    # No dropout (ACT: 0.1). With state observations the decoder's memory is 2 tokens [z, state]
    # and the state reaches the action queries through one cross-attention output; trained with
    # dropout there, the network's deterministic (evaluation) output was far from its training
    # output on its own training demos (normalised L1 0.44 against 0.25 for single dropout
    # passes at a demo's first step; most of the gap from the first decoder layer's
    # cross-attention residual), and the paper-size policy succeeded 0/1000 on transfer cube,
    # also from its training resets (results/train_act_aloha/).
    c.policy.dropout = 0.0
    c.policy.attention_dropout = 0.0
    c.eval.weights = "params"
    c.eval.decoder = "temporal_ensemble"  # how ACT's paper evaluates (its 80-90% on transfer cube)
    c.eval.episodes = 100
    if "image" in opts:
        set_released_image(c, task)
    if "runlocal" in opts:
        c.dataset += "_small"
        p = c.policy
        p.d_model, p.ff_dim, p.heads = 64, 128, 4
        p.enc_layers, p.dec_layers, p.cvae_layers = 1, 1, 1
        p.horizon = p.action_horizon = 20
        t.batch_size, t.num_steps, t.warmup_steps = 16, 100, 10
        t.ckpt_every, t.log_every, t.steps_per_call = 50, 10, 10
        c.eval.episodes = c.eval.batch_size = 4
        c.eval.max_steps = 100
        if "image" in opts:
            c.env_config = "cameras=('top',);image_size=(48,64)"
            p.backbone_width = 8
    return c


def set_released_image(c, task: str) -> None:
    """ACT's released training of a simulated task from its top camera (constants.py: camera
    'top', 50 episodes; utils.load_data: 80% of them train, the rest validate; imitate_episodes.py:
    batch 8, lr 1e-5 for the whole network, AdamW weight decay 1e-4, no schedule, dropout 0.1,
    2000 epochs). It evaluates the checkpoint of least validation loss; ours the last one."""
    c.obs_type = "pixels_agent_pos"
    c.env_config = "cameras=('top',);image_size=(480,640)"
    c.dataset = f"workdir/demos/aloha_{task}_pixels_top"
    c.policy.dropout = c.policy.attention_dropout = 0.1  # camera features: the released dropout
    t = c.train
    c.max_episodes = 40  # the first 40 (the released split: a random 40)
    t.batch_size, t.lr, t.weight_decay = 8, 1e-5, 1e-4
    t.warmup_steps, t.final_lr_fraction = 0, 1.0  # a constant lr
    # An epoch of ACT's EpisodicDataset draws one random step from each training episode:
    # 40 / 8 = 5 batches, so 2000 epochs are 10,000 steps.
    t.num_steps, t.ckpt_every = 10_000, 2000
