"""Computes the chunk-size labels of a demonstration folder (the heuristic of
`aloha_jax.data.chunk_labels`), stores them beside the demos and prints their distribution per
expert phase.

    python -m experiments.label_chunks --workdir=workdir/demos/aloha_transport_place

Writes DIR/chunk_labels.npz (label [N] class indices, sizes, the heuristic config) and
DIR/chunk_labels.json ({"sizes", "config", "distribution": {phase: {"steps", K: fraction}}}).
Training an adaptive config computes the same labels on first use.
"""

from __future__ import annotations

import os
import sys

from absl import app, flags

FLAGS = flags.FLAGS
flags.DEFINE_string("workdir", None, "a generate_demos folder", required=True)
flags.DEFINE_list("sizes", [], "chunk sizes (default: 5,10,...,30)")
flags.DEFINE_string("overrides", "", "heuristic overrides 'key=value;key=value' (see chunk_labels.default_config)")


def main(argv):
    del argv
    from aloha_jax import io, overrides
    from aloha_jax.data import chunk_labels, dataset, demos

    try:
        meta = dataset.load_meta(FLAGS.workdir)
        arrays = demos.load(FLAGS.workdir)
        config = chunk_labels.default_config(meta.get("env", ""))
        if FLAGS.sizes:
            config.sizes = tuple(int(s) for s in FLAGS.sizes)
        config.update(overrides.parse(config, FLAGS.overrides, "the chunk-label heuristic"))
        phases = meta.get("phase_names", ())
        labels = chunk_labels.load_or_compute(FLAGS.workdir, arrays, config, phases)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    dist = chunk_labels.distribution(labels, config.sizes, arrays.get("phase"), phases)
    io.write_json(os.path.join(FLAGS.workdir, "chunk_labels.json"),
                  {"sizes": list(config.sizes), "config": config.to_dict(), "distribution": dist})
    sizes = list(config.sizes)
    print("| phase | steps | " + " | ".join(f"K={k}" for k in sizes) + " | mean K |")
    print("|---|---:|" + "---:|" * (len(sizes) + 1))
    for name, d in dist.items():
        mean_k = sum(k * d[str(k)] for k in sizes)
        print(f"| {name} | {d['steps']} | " + " | ".join(f"{d[str(k)]:.2f}" for k in sizes) + f" | {mean_k:.1f} |")
    return 0


if __name__ == "__main__":
    app.run(main)
