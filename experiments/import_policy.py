"""Imports a LeRobot policy (`pretrained_model/` folder) as a run folder every script that loads
`--policy` accepts (evaluate, sweep with every decoder, render, the gym face).

    python -m experiments.import_policy --lerobot=outputs/train/act_aloha/checkpoints/last/pretrained_model \
        --env=aloha_transfer_cube --workdir=workdir/runs/act_from_lerobot

ACT for now (observation.state and cameras; aloha_jax.policies.lerobot). The run observes the
env through `pixels_agent_pos` with the policy's cameras at its image size (`--env_config` adds
overrides); the env's observation and action sizes must be the policy's. Its eval decoder is
LeRobot's: temporal ensembling where the config sets temporal_ensemble_coeff, else open loop
over n_action_steps. Writes WORKDIR/config.json (naming the folder it came from),
norm_stats.npz and checkpoints/0/, atomically.
"""

from __future__ import annotations

import os

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("lerobot", None, "a LeRobot pretrained_model folder (config.json, model.safetensors, ...)",
                    required=True)
flags.DEFINE_string("env", None, "the task to evaluate it in (envs.ALL_ENVS), e.g. aloha_transfer_cube", required=True)
flags.DEFINE_string("env_config", "", "further env overrides 'key=value;key=value' (the cameras and image size "
                    "come from the policy)")
flags.DEFINE_string("workdir", None, "output run folder (must not exist)", required=True)


def run_config(lr: dict, policy_config, env: str, env_config: str):
    """The run's experiment config: the env observed as the policy's inputs name it."""
    from experiments.configs import common

    cameras = [k.removeprefix("observation.images.") for k, f in lr["input_features"].items() if f["type"] == "VISUAL"]
    _, height, width = lr["input_features"][f"observation.images.{cameras[0]}"]["shape"]
    c = common.base(env, "pixels_agent_pos", "", "act")
    c.policy = policy_config
    c.env_config = ";".join(filter(None, [f"cameras={tuple(cameras)!r}", f"image_size=({height},{width})", env_config]))
    c.eval.weights, c.eval.episodes = "params", 0
    coeff = lr.get("temporal_ensemble_coeff")
    c.eval.decoder = "temporal_ensemble" if coeff is not None else "open_loop"
    if coeff is not None and coeff != 0.01:
        raise ValueError(f"temporal_ensemble_coeff={coeff}: our temporal_ensemble decoder weighs by exp(-0.01 i)")
    return c


def check_env(config, lr: dict) -> None:
    """The env's observation and action sizes against the policy's features (one-line ValueError)."""
    from aloha_jax import runs
    from aloha_jax.policies.lerobot import our_key

    env = runs.make_env(config)
    obs = env.observation_size  # {"agent_pos": 14, "pixels": {camera: (H, W, 3)}}
    sizes = {"agent_pos": obs.get("agent_pos"), **{f"pixels.{cam}": s for cam, s in obs.get("pixels", {}).items()}}
    for name, feature in lr["input_features"].items():
        shape = list(feature["shape"])
        want = shape[0] if feature["type"] != "VISUAL" else (shape[1], shape[2], shape[0])
        have = sizes.get(our_key(name))
        if have != want:
            raise ValueError(f"--env={config.env}: observation {our_key(name)} is {have}, the policy's {name} is {want}")
    action = lr["output_features"]["action"]["shape"][0]
    if env.action_size != action:
        raise ValueError(f"--env={config.env}: {env.action_size} actions, the policy has {action}")


def main(argv):
    del argv
    from aloha_jax import runs
    from aloha_jax.policies import lerobot
    from aloha_jax.utils import io

    lr, _, _ = lerobot.read_folder(FLAGS.lerobot)
    policy_config, params, normalizer = lerobot.read_act(FLAGS.lerobot)
    config = run_config(lr, policy_config, FLAGS.env, FLAGS.env_config)
    check_env(config, lr)
    size = runs.write_run(FLAGS.workdir, config, normalizer, params, command=cli.command(),
                          imported_from={"lerobot": io.portable(os.path.abspath(FLAGS.lerobot))})
    print(f"imported {FLAGS.lerobot} (LeRobot {lr['type']}) -> {FLAGS.workdir} ({size / 1e6:.1f} MB), "
          f"eval decoder {config.eval.decoder}")
    return 0


if __name__ == "__main__":
    cli.run(main)
