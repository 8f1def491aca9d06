"""Decoder x noise-level sweep of a trained policy, every cell one fused jit over its episodes.

    python -m experiments.sweep --config.policy=RUN --config.weak_policy=RUN \\
        --config.decoders=open_loop,closed_loop,ema,warmstart,lowvar,temporal_ensemble,bid \\
        --config.noise=0,1.0,1.5 --config.episodes=1000 --config.seeds=3 --workdir=OUT

The sweep is a config (experiments/configs/sweep.py, whose comments say what each entry means);
every entry is a --config.<entry> override. Writes OUT/results.csv, OUT/results.json
({"config", "git_commit", "card", "complete", "cells": [...]}, Wilson 95% intervals; rewritten
after every cell) and OUT/success_vs_noise.png, and prints the table; --resume runs only the
cells a stopped sweep of the same config left. Across hosts, one process each
(docs/reproduce.md): add `--coordinator=HOST0:PORT --num_processes=N --process_id=i`; the
episodes are sharded over every host's devices, every process computes the whole table and
process 0 writes OUT.
"""

from __future__ import annotations

from absl import flags

from experiments import cli
from experiments.configs import sweep as sweep_config

FLAGS = flags.FLAGS
cli.distributed_flags()
cli.define_config_dict("config", sweep_config.get_config(), "the sweep (experiments/configs/sweep.py); set its "
                       "entries with --config.<entry>=value")
flags.DEFINE_string("workdir", None, "output folder", required=True)
flags.DEFINE_bool("resume", False, "keep the cells a stopped sweep of the same config, commit and device finished "
                  "in --workdir and run only the rest (none there: run them all)")
flags.DEFINE_bool("progress", True, "show each cell's progress (a bar on a terminal, lines otherwise)")


def main(argv):
    del argv
    from aloha_jax.eval import sweep_job

    sweep_job.run(FLAGS.config, FLAGS.workdir, resume=FLAGS.resume, progress=FLAGS.progress, command=cli.command())
    return 0


if __name__ == "__main__":
    cli.run(main)
