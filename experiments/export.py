"""Exports the evaluation weights of a training run as a small, self-contained run folder (no
optimizer state): what `experiments.sweep` / `experiments.evaluate` load, a few MB for small models.

    python -m experiments.export --policy=RUN --step=2000 --workdir=experiments/policies/pusht_weak

OUT/config.json, OUT/norm_stats.npz and OUT/checkpoints/<step>/ (orbax, `state` holding only the
weights named by the run's eval.weights), written to a temporary folder and renamed at the end.
"""

from __future__ import annotations

import os
import shutil
import tempfile

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("policy", None, "run folder written by experiments.train", required=True)
flags.DEFINE_integer("step", None, "checkpoint step (absent: the latest)", lower_bound=0)
flags.DEFINE_string("workdir", None, "output run folder (must not exist)", required=True)


def main(argv):
    del argv
    import orbax.checkpoint as ocp

    from aloha_jax import runs
    from aloha_jax.utils import io

    if os.path.exists(FLAGS.workdir):
        raise ValueError(f"--workdir={FLAGS.workdir} exists; choose a new folder")
    meta = runs.read_meta(FLAGS.policy)
    weights = meta["config"].eval.weights
    _, _, _, params, step = runs.load(FLAGS.policy, weights, FLAGS.step)
    parent = os.path.dirname(os.path.abspath(FLAGS.workdir))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="." + os.path.basename(FLAGS.workdir) + ".", dir=parent)
    try:
        exported = {"workdir": io.portable(os.path.abspath(FLAGS.policy)), "step": int(step), "weights": weights}
        io.write_json(os.path.join(tmp, runs.CONFIG), dict(meta, config=meta["config"].to_dict(), exported_from=exported))
        shutil.copy(os.path.join(FLAGS.policy, runs.STATS), os.path.join(tmp, runs.STATS))
        with ocp.CheckpointManager(os.path.join(tmp, runs.CHECKPOINTS)) as mgr:
            mgr.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave({runs.weights_key(weights): params})))
            mgr.wait_until_finished()
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a run folder is meant to be shared
        os.replace(tmp, FLAGS.workdir)
    finally:
        if os.path.exists(tmp):
            shutil.rmtree(tmp)
    size = sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(FLAGS.workdir) for f in fs)
    print(f"exported {FLAGS.policy} step {step} ({weights} weights) -> {FLAGS.workdir} ({size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    cli.run(main)
