"""Exports the evaluation weights of a training run as a small, self-contained run folder (no
optimizer state): what `experiments.sweep` / `experiments.evaluate` load, a few MB for small models.

    python -m experiments.export --policy=RUN --step=2000 --workdir=experiments/policies/pusht_weak

OUT/config.json, OUT/norm_stats.npz and OUT/checkpoints/<step>/ (orbax, `state` holding only the
weights named by the run's eval.weights), written to a temporary folder and renamed at the end.
"""

from __future__ import annotations

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("policy", None, "run folder written by experiments.train", required=True)
flags.DEFINE_integer("step", None, "checkpoint step (absent: the latest)", lower_bound=0)
flags.DEFINE_string("workdir", None, "output run folder (must not exist)", required=True)


def main(argv):
    del argv
    from aloha_jax import runs

    out = runs.export(FLAGS.policy, FLAGS.workdir, FLAGS.step)
    print(f"exported {FLAGS.policy} step {out['step']} ({out['weights']} weights) -> {FLAGS.workdir} "
          f"({out['bytes'] / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    cli.run(main)
