"""Trains a policy on stored demonstrations, then evaluates it.

    python -m experiments.train --config=experiments/configs/pusht_diffusion.py --workdir=DIR
    python -m experiments.train --config=experiments/configs/pusht_diffusion.py:runlocal --workdir=DIR

Override any config entry with --config.key=value (e.g. --config.train.num_steps=5000). Running
again on the same workdir resumes from its latest checkpoint. Writes DIR/config.json,
norm_stats.npz, checkpoints/, metrics.jsonl, tensorboard/, and eval.json (see WORKSPACE.md).
"""

from __future__ import annotations

import os
import sys

from absl import app, flags
from ml_collections import config_flags

FLAGS = flags.FLAGS
config_flags.DEFINE_config_file("config", None, "experiment config file[:options]", lock_config=True)
flags.DEFINE_string("workdir", None, "run folder", required=True)
flags.DEFINE_bool("progress", True, "show a progress bar")


def main(argv):
    del argv
    from absl import logging

    logging.set_verbosity(logging.WARNING)  # orbax logs every save at INFO
    from aloha_jax import runs, train

    config = FLAGS.config
    if config is None:
        raise app.UsageError("--config is required, e.g. --config=experiments/configs/pusht_diffusion.py")
    try:
        env, data, norm, policy = runs.build(config, FLAGS.workdir)
        trainer = train.Trainer(config.train, policy, data)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    os.makedirs(FLAGS.workdir, exist_ok=True)
    meta = train.write_run_files(FLAGS.workdir, config, norm)
    meta["command"] = " ".join(sys.argv)
    try:
        state = trainer.run(FLAGS.workdir, meta, progress=FLAGS.progress)
    except ValueError as e:  # e.g. a corrupt checkpoint to resume from
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"trained {int(state.step)} steps -> {FLAGS.workdir}")
    if config.eval.episodes > 0:
        from aloha_jax.evaluate import evaluate_run, format_summary

        summary = evaluate_run(FLAGS.workdir, config.eval.episodes)
        print(format_summary(config.env, summary))
    return 0


if __name__ == "__main__":
    app.run(main)
