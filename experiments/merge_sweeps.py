"""Merges the results of several sweeps (one per trained policy, e.g. one per chunk size) into one
table: every cell keeps its fields and gains its sweep's policy (`checkpoint`: run folder and
step) and the policy-config values named by --keys.

    python -m experiments.merge_sweeps --sweeps=OUT/k1,OUT/k10,OUT/k100 --keys=chunk=policy.horizon \
        --workdir=OUT/merged

Writes OUT/merged/results.json ({"config", "git_commit", "cells"}) atomically, and prints the
table; reads nothing but the sweeps' results.json.
"""

from __future__ import annotations

import os
import sys

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_list("sweeps", None, "sweep folders written by experiments.sweep", required=True)
flags.DEFINE_list("keys", [], "NAME=dotted.key of each sweep's policy config to copy into its cells "
                  "(e.g. chunk=policy.horizon)")
flags.DEFINE_string("workdir", None, "output folder for results.json", required=True)


def lookup(config: dict, dotted: str, where: str):
    """config's value at a dotted key; a one-line error names the sweep and the key."""
    value = config
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise ValueError(f"--keys: {where}'s policy config has no key {dotted!r}")
        value = value[part]
    return value


def merge(sweeps: list[dict], names: list[str], keys: dict[str, str]) -> list[dict]:
    """The cells of every sweep, each with `checkpoint` and the `keys` values of its sweep."""
    cells = []
    for sweep, name in zip(sweeps, names):
        cfg = sweep["config"]
        extra = {k: lookup(cfg["policy_config"], dotted, name) for k, dotted in keys.items()}
        checkpoint = f"{cfg.get('policy_run', cfg['policy'])}@{cfg['policy_step']}"  # older sweeps: "policy"
        cells += [{**c, **extra, "checkpoint": checkpoint} for c in sweep["cells"]]
    return cells


def shared(sweeps: list[dict]) -> dict:
    """The sweep-config entries every sweep agrees on (the policy, its config and size, the noise
    model, ...), so the merged table says what it measured; the entries that differ are in each
    cell (decoder, noise, episodes, ...) or its `checkpoint`."""
    from aloha_jax import policies

    first = sweeps[0]["config"]
    common = {k: v for k, v in first.items() if k != "command" and all(s["config"].get(k) == v for s in sweeps[1:])}
    if "policy_config" in common:
        common.update(policies.size(common["policy_config"].get("policy", {})))
    return common


def main(argv):
    del argv
    from aloha_jax.utils import io

    keys = {}
    for item in FLAGS.keys:
        name, sep, dotted = item.partition("=")
        if not sep or not name or not dotted:
            raise ValueError(f"--keys: {item!r} is not NAME=dotted.key (e.g. chunk=policy.horizon)")
        keys[name] = dotted
    sweeps = []
    for folder in FLAGS.sweeps:
        path = os.path.join(folder, "results.json")
        if not os.path.isfile(path):
            raise ValueError(f"--sweeps: {path} is missing (written by experiments.sweep)")
        sweep = io.read_json(path)
        if not sweep.get("complete"):
            raise ValueError(f"--sweeps: {path} is a sweep that did not finish (complete: false)")
        sweeps.append(sweep)
    cells = merge(sweeps, FLAGS.sweeps, keys)
    config = {**shared(sweeps), "sweeps": FLAGS.sweeps, "keys": keys, "command": " ".join(sys.argv),
              "sweep_commits": [s["git_commit"] for s in sweeps]}
    io.write_json(os.path.join(FLAGS.workdir, "results.json"), {"config": config, "git_commit": io.git_commit(),
                                                                "cells": cells})
    for c in cells:
        lo, hi = c["success_ci95"]
        tags = " ".join(f"{k}={c[k]}" for k in keys)
        print(f"{tags} {c['decoder']} noise {c['noise']:g}: {c['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] "
              f"({c['episodes']} episodes, {c['checkpoint']})")
    return 0


if __name__ == "__main__":
    cli.run(main)
