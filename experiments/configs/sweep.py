"""A decoder x noise-level sweep of a trained policy (`python -m experiments.sweep`): every entry
is a `--config.<entry>=value` override; lists are comma-separated. The policies' own settings
(sampler, steps, dtype, temperature) are overrides of their configs in `policy_overrides`.
"""

from __future__ import annotations

import ml_collections
from ml_collections import config_dict


def get_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.policy = ""  # the strong policy: a run folder written by experiments.train (required)
    c.weak_policy = ""  # BID's weak policy: a run folder ('': the strong run itself)
    c.weak_step = config_dict.placeholder(int)  # its checkpoint (None: the latest; BID's "early checkpoint")
    c.env = ""  # the task the policy was trained on, checked against the run ('': the run's)
    # each a name (aloha_jax.decoding.make: open_loop@5, bid:rho=0.9, ...) or LABEL=NAME, whose
    # cells are labelled LABEL (e.g. bid_open_loop=bid_lerobot@5)
    c.decoders = "open_loop,closed_loop,ema,temporal_ensemble,bid"
    c.noise = "0,1.0,1.5"  # action-noise levels (numbers >= 0) of noise_model
    # 'chunk' (envs.noise.ChunkNoise, the BID reference code's: from each planned prediction, t-1
    # included, correlated across replans) or 'step' (ActionNoise: differences of the executed
    # actions, redrawn every 5 steps; much stronger)
    c.noise_model = "chunk"
    c.episodes = 100  # per cell and seed
    c.seeds = 1  # episode-seed sets per cell
    # first episode seed (None: the policy run's eval.seed, whose episodes are disjoint from the
    # demos of generate_demos --seed 0); episode i starts from utils.seeds.episode_seeds(seed, n)[i]
    c.seed = config_dict.placeholder(int)
    c.batch_size = config_dict.placeholder(int)  # episodes per jitted rollout (None: the run's eval.batch_size)
    c.max_steps = config_dict.placeholder(int)  # steps per episode (None: the task's episode_length)
    c.bid_samples = config_dict.placeholder(int)  # BID's candidates per policy (None: each BID decoder's own)
    # "key=value;key=value" over both policies' configs, e.g. "sampler=ddpm;num_inference_steps=100"
    # (the released Diffusion Policy), "dtype=bfloat16", "temperature=0.5" (BID's VQ-BeT)
    c.policy_overrides = ""
    c.env_config = ""  # a changed scene: "key=value;key=value" over the run's env config; same observations
    c.init_shift = 0.0  # robustness: objects' initial pose moved up to this far (env units: m / px)
    c.init_yaw_deg = 0.0  # and turned up to this many degrees
    c.obs_noise = 0.0  # Gaussian noise std on the policy's non-image observations
    # robustness settings, each a cell row per decoder on one compiled rollout: nominal, pose,
    # obs, pose+obs ('': the one setting the magnitudes above give)
    c.settings = ""
    c.stack_weak = False  # BID: strong and weak candidates in one sampler call (a checkpoint of the same run)
    # of decoders: MP4s of one episode under each, alone and side by side (the first that the
    # last one solves and the first does not, else the first where they differ, else episode 0)
    c.video_decoders = ""
    c.video_noise = config_dict.placeholder(float)  # the videos' noise level, one of noise (None: the largest)
    return c
