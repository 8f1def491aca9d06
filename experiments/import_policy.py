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


def main(argv):
    del argv
    from aloha_jax import runs
    from aloha_jax.policies import lerobot
    from aloha_jax.utils import io

    from experiments.configs import common

    lr, _, _ = lerobot.read_folder(FLAGS.lerobot)
    policy_config, params, normalizer = lerobot.read_act(FLAGS.lerobot)
    config = common.imported(lr, policy_config, FLAGS.env, FLAGS.env_config)
    lerobot.check_env(runs.make_env(config), lr, f"--env={config.env}")
    size = runs.write_run(FLAGS.workdir, config, normalizer, params, command=cli.command(),
                          imported_from={"lerobot": io.portable(os.path.abspath(FLAGS.lerobot))})
    print(f"imported {FLAGS.lerobot} (LeRobot {lr['type']}) -> {FLAGS.workdir} ({size / 1e6:.1f} MB), "
          f"eval decoder {config.eval.decoder}")
    return 0


if __name__ == "__main__":
    cli.run(main)
