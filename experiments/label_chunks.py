"""Computes the chunk-size labels of a demonstration folder (the heuristic of
`aloha_jax.data.chunk_labels`, the labels training computes for itself) and prints their
distribution per expert phase.

    python -m experiments.label_chunks --demos=DEMOS --workdir=OUT

Reads DEMOS (writing nothing there) and writes OUT/chunk_labels.npz (label [N] class indices,
sizes, the heuristic config as JSON) and OUT/chunk_labels.json ({"demos", "sizes", "config",
"distribution": {phase: {"steps", K: fraction}}}).
"""

from __future__ import annotations

import json
import os

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("demos", None, "a generate_demos folder", required=True)
flags.DEFINE_string("workdir", None, "output folder", required=True)
flags.DEFINE_list("sizes", [], "chunk sizes (default: 5,10,...,30)")
flags.DEFINE_string("overrides", "", "heuristic overrides 'key=value;key=value' (see chunk_labels.default_config)")


def main(argv):
    del argv
    import numpy as np

    from aloha_jax.data import chunk_labels, demos
    from aloha_jax.utils import io, overrides

    meta = demos.load_meta(FLAGS.demos)
    arrays = demos.load(FLAGS.demos)
    config = chunk_labels.default_config(meta.get("env", ""))
    if FLAGS.sizes:
        try:
            config.sizes = tuple(int(s) for s in FLAGS.sizes)
        except ValueError:
            raise ValueError(f"--sizes must be integers, got {FLAGS.sizes}") from None
    config.update(overrides.parse(config, FLAGS.overrides, "the chunk-label heuristic"))
    phases = meta.get("phase_names", ())
    labels = chunk_labels.compute(arrays, config, phases)
    dist = chunk_labels.distribution(labels, config.sizes, arrays.get("phase"), phases)
    io.write_npz(os.path.join(FLAGS.workdir, "chunk_labels.npz"),
                 {"label": labels, "sizes": np.asarray(config.sizes, np.int32),
                  "config": np.asarray(json.dumps(config.to_dict(), sort_keys=True, default=list))})
    io.write_result(os.path.join(FLAGS.workdir, "chunk_labels.json"),
                  {"demos": FLAGS.demos, "sizes": list(config.sizes), "config": config.to_dict(), "distribution": dist})
    sizes = list(config.sizes)
    print("| phase | steps | " + " | ".join(f"K={k}" for k in sizes) + " | mean K |")
    print("|---|---:|" + "---:|" * (len(sizes) + 1))
    for name, d in dist.items():
        mean_k = sum(k * d[str(k)] for k in sizes)
        print(f"| {name} | {d['steps']} | " + " | ".join(f"{d[str(k)]:.2f}" for k in sizes) + f" | {mean_k:.1f} |")
    return 0


if __name__ == "__main__":
    cli.run(main)
