"""Exports the evaluation weights of a training run as a small, self-contained run folder (no
optimizer state): what `experiments.sweep` / `experiments.evaluate` load, a few MB for small models.

    python -m experiments.export --workdir=RUN --step=2000 --out=policies/pusht_weak

OUT/config.json, OUT/norm_stats.npz and OUT/checkpoints/<step>/ (orbax, `state` holding only the
weights named by the run's eval.weights), written to a temporary folder and renamed at the end.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile

from absl import app, flags

FLAGS = flags.FLAGS
flags.DEFINE_string("workdir", None, "run folder written by experiments.train", required=True)
flags.DEFINE_integer("step", -1, "checkpoint step (-1: the latest)")
flags.DEFINE_string("out", None, "output run folder (must not exist)", required=True)


def main(argv):
    del argv
    from absl import logging

    logging.set_verbosity(logging.WARNING)
    import json

    import orbax.checkpoint as ocp

    from aloha_jax import io, runs

    if os.path.exists(FLAGS.out):
        print(f"error: {FLAGS.out} exists; choose a new folder", file=sys.stderr)
        return 2
    try:
        config = runs.read_config(FLAGS.workdir)
        weights = config.eval.weights
        _, _, _, params, step = runs.load(FLAGS.workdir, weights, None if FLAGS.step < 0 else FLAGS.step)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    parent = os.path.dirname(os.path.abspath(FLAGS.out))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="." + os.path.basename(FLAGS.out) + ".", dir=parent)
    try:
        with open(os.path.join(FLAGS.workdir, "config.json")) as f:
            meta = json.load(f)
        meta["exported_from"] = {"workdir": os.path.abspath(FLAGS.workdir), "step": int(step), "weights": weights}
        io.write_json(os.path.join(tmp, "config.json"), meta)
        shutil.copy(os.path.join(FLAGS.workdir, "norm_stats.npz"), os.path.join(tmp, "norm_stats.npz"))
        key = "ema_params" if weights == "ema" else "params"
        with ocp.CheckpointManager(os.path.join(tmp, "checkpoints")) as mgr:
            mgr.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave({key: params})))
            mgr.wait_until_finished()
        os.replace(tmp, FLAGS.out)
    finally:
        if os.path.exists(tmp):
            shutil.rmtree(tmp)
    size = sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(FLAGS.out) for f in fs)
    print(f"exported {FLAGS.workdir} step {step} ({weights} weights) -> {FLAGS.out} ({size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    app.run(main)
