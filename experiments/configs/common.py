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


def imported(lr: dict, policy_config: ml_collections.ConfigDict, env: str, env_config: str) -> ml_collections.ConfigDict:
    """A run of a LeRobot ACT (`lr`: its config.json; `policy_config`: ours,
    `aloha_jax.policies.lerobot.act_config`) on `env`, observed as the policy's inputs name it:
    pixels_agent_pos with its cameras at its image size (`env_config` adds overrides); its eval
    decoder LeRobot's (temporal ensembling where temporal_ensemble_coeff is set, else open loop)."""
    cameras = [k.removeprefix("observation.images.") for k, f in lr["input_features"].items() if f["type"] == "VISUAL"]
    _, height, width = lr["input_features"][f"observation.images.{cameras[0]}"]["shape"]
    c = base(env, "pixels_agent_pos", "", "act")
    c.policy = policy_config
    c.env_config = ";".join(filter(None, [f"cameras={tuple(cameras)!r}", f"image_size=({height},{width})", env_config]))
    c.eval.weights, c.eval.episodes = "params", 0
    coeff = lr.get("temporal_ensemble_coeff")
    if coeff is not None and coeff != 0.01:
        raise ValueError(f"temporal_ensemble_coeff={coeff}: our temporal_ensemble decoder weighs by exp(-0.01 i)")
    c.eval.decoder = "temporal_ensemble" if coeff is not None else "open_loop"
    return c
