"""Pieces every experiment config shares: a run = env + dataset + policy + train + eval."""

from __future__ import annotations

import ml_collections

from aloha_jax import policies, train


def base(env: str, obs_type: str, dataset: str, policy: str) -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.env = env
    c.obs_type = obs_type
    c.env_config = ""  # env overrides 'key=value;key=value' (as generate_demos --env_config), e.g. cameras
    c.dataset = dataset  # a generate_demos workdir
    c.max_episodes = 0  # 0: every stored episode
    c.policy = policies.default_config(policy)
    c.train = train.default_config()
    c.eval = ml_collections.ConfigDict()
    c.eval.episodes = 100  # after training; 0 skips it
    c.eval.batch_size = 100
    c.eval.decoder = "open_loop"
    c.eval.max_steps = 0  # 0: the task's episode_length
    c.eval.seed = 100_000  # episode seeds disjoint from the demos' (generate_demos --seed 0)
    c.eval.weights = "ema"  # or "params"
    return c


def parse(arg: str, valid: set[str]) -> set[str]:
    opts = set(filter(None, (arg or "").split(",")))
    bad = sorted(opts - valid)
    if bad:
        raise ValueError(f"unknown config option(s) {bad}; valid: {sorted(valid)}")
    return opts
