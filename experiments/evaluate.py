"""Rolls a trained policy out in the batched env and reports success with a 95% interval.

    python -m experiments.evaluate --workdir=DIR --episodes=1000

Open-loop chunk execution by default (the run's eval.decoder); writes DIR/eval.json
({"config", "git_commit", "checkpoint_step", "decoder", "summary"}), atomically.
`--init_from=DEMOS` starts the episodes from a dataset's stored initial states instead.
"""

from __future__ import annotations

import os
import sys

from absl import app, flags

FLAGS = flags.FLAGS
flags.DEFINE_string("workdir", None, "a run folder written by experiments.train", required=True)
flags.DEFINE_integer("episodes", 0, "episodes (0: the run config's eval.episodes)")
flags.DEFINE_integer("batch_size", 0, "episodes per jitted rollout (0: the config's eval.batch_size)")
flags.DEFINE_integer("seed", -1, "episode seed (-1: the config's eval.seed)")
flags.DEFINE_string("decoder", "", "decoder (default: the config's eval.decoder)")
flags.DEFINE_string("weights", "", "ema or params (default: the config's eval.weights)")
flags.DEFINE_integer("step", -1, "checkpoint step (-1: the latest)")
flags.DEFINE_string("init_from", "", "a demos folder: start episode i from its episode i's initial object state "
                    "(e.g. the training demos, against fresh resets: how much the policy generalises); "
                    "writes DIR/eval_init_from.json")


def main(argv):
    del argv
    from absl import logging

    logging.set_verbosity(logging.WARNING)  # orbax logs every save at INFO
    from aloha_jax.evaluate import evaluate_run, format_summary

    try:
        s = evaluate_run(FLAGS.workdir, FLAGS.episodes, FLAGS.batch_size, FLAGS.seed, FLAGS.decoder,
                         FLAGS.weights, FLAGS.step, FLAGS.init_from)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    import json

    cfg = json.load(open(os.path.join(FLAGS.workdir, "config.json")))["config"]
    print(format_summary(cfg["env"], s))
    return 0


if __name__ == "__main__":
    app.run(main)
