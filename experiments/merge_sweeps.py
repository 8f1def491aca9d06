"""Merges the results of several sweeps (one per trained policy, e.g. one per chunk size) into one
table: every cell keeps its fields and gains its sweep's policy (`checkpoint`: run folder and
step) and the policy-config values named by --keys.

    python -m experiments.merge_sweeps --sweeps=OUT/k1,OUT/k10,OUT/k100 --keys=chunk=policy.horizon \
        --workdir=OUT/merged

With --compare=FIELD=BASELINE (e.g. dtype=float32; several baselines joined by ',', e.g.
decoder=closed_loop,open_loop, each cell against the one that matches it), every cell whose
FIELD is not a BASELINE also gets `versus`: its difference from the baseline cell of the same
decoder, noise level, setting, sampler, action horizon, task and --keys values, and whether it
lies inside the baseline's 95% interval. Where both cells ran the same episodes under the same
noise draws (the same `episode_set`, per-episode outcomes kept) the difference is paired,
episode by episode (success: Newcombe's interval for paired rates; mean max reward: the normal
interval of the paired differences; `paired: true`); otherwise the two are independent samples
(Newcombe's hybrid score interval; the two normal intervals combined).

Writes OUT/merged/results.json ({"config" with each sweep's commit and card, "git_commit", "cells"};
every absolute path made relative to the repository, or `<outside>/` and its last component when
outside it) atomically (a cell two sweeps both ran, with the same episodes and outcome, is kept
once; with --plot=NAME+NAME2 also OUT/merged/by_NAME_NAME2.png), and prints the table; reads
nothing but the sweeps' results.json and episodes.npz. A sweep that ran on a tree with
uncommitted changes (its commit "-dirty-...") is refused unless --allow_dirty, as a script
writing into results/ from such a tree is.
"""

from __future__ import annotations

import math
import os

import numpy as np

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_list("sweeps", None, "sweep folders written by experiments.sweep", required=True)
flags.DEFINE_list("keys", [], "NAME=dotted.key of each sweep's policy config to copy into its cells "
                  "(e.g. chunk=policy.horizon)")
flags.DEFINE_string("compare", "", "FIELD=BASELINE: each cell whose FIELD differs from BASELINE against the "
                    "baseline cell of the same decoder, noise level, setting, sampler, action horizon, task and "
                    "--keys values (e.g. dtype=float32; several baselines joined by ',': decoder=closed_loop,open_loop)")
flags.DEFINE_string("plot", "", "--keys names joined by '+' (e.g. demos+size): also write OUT/by_NAMES.png, mean "
                    "max reward and success against their values, one line per decoder and noise level")
flags.DEFINE_list("band", [], "LO,HI: shade this interval of the --plot's mean max reward axis (e.g. a calibration "
                  "rule's band, 0.70,0.88)")
flags.DEFINE_bool("partial", False, "also merge sweeps that stopped before their last cell (complete: false); "
                  "the merged config lists them as `incomplete_sweeps`")
flags.DEFINE_string("workdir", None, "output folder for results.json", required=True)

# What makes two cells the same condition for --compare (with the --keys names); "setting" is
# "nominal" in sweeps that predate it.
MATCH = ("decoder", "noise", "setting", "denoise", "action_horizon", "task")


def lookup(config: dict, dotted: str, where: str):
    """config's value at a dotted key; a one-line error names the sweep and the key."""
    value = config
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise ValueError(f"--keys: {where}'s policy config has no key {dotted!r}")
        value = value[part]
    return value


def merge(sweeps: list[dict], names: list[str], keys: dict[str, str], outcomes=None) -> list[dict]:
    """The cells of every sweep, each with `checkpoint` and the `keys` values of its sweep, and
    (given `outcomes`, per sweep a list per cell, `report.read_outcomes`'s) its per-episode
    arrays under "_outcomes" (kept out of the written table)."""
    cells = []
    for i, (sweep, name) in enumerate(zip(sweeps, names)):
        cfg = sweep["config"]
        extra = {k: lookup(cfg["policy_config"], dotted, name) for k, dotted in keys.items()}
        checkpoint = f"{cfg.get('policy_run', cfg['policy'])}@{cfg['policy_step']}"  # older sweeps: "policy"
        per_cell = outcomes[i] if outcomes else [None] * len(sweep["cells"])
        # the per-episode outcomes stay in each sweep's episodes.npz, which a merged cell names
        where = lambda c: {"outcomes": f"{name}/{c['outcomes']}"} if isinstance(c.get("outcomes"), str) else {}
        cells += [{**c, **extra, "setting": regime(c.get("setting", "nominal"), cfg.get("env_config", "")),
                   "checkpoint": checkpoint, **where(c), **({"_outcomes": o} if o else {})}
                  for c, o in zip(sweep["cells"], per_cell)]
    return cells


def regime(setting: str, env_config: str) -> str:
    """A cell's setting as the merged table names it: a sweep run in a changed scene
    (`sweep --config.env_config`) names the change, so that cells of two scenes are never taken for
    one condition: ("nominal", "goal_move=0.06") -> "goal_move=0.06", ("obs", ...) ->
    "goal_move=0.06+obs"."""
    if not env_config:
        return setting
    return env_config if setting == "nominal" else f"{env_config}+{setting}"


def drop_repeats(cells: list[dict]) -> tuple[list[dict], int]:
    """The cells less each that repeats an earlier one: the same policy, decoder, condition and
    episodes with the same outcome, episode by episode where both kept theirs (a cell two sweeps
    both ran), and how many went."""
    fields = ("checkpoint", "decoder_spec", *MATCH, "dtype", "temperature", "episode_set", "episodes",
              "success_rate", "mean_max_reward")
    same = lambda a, b: (a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)) if a and b else True
    seen, kept = {}, []
    for c in cells:
        key = tuple(str(c.get(k)) for k in fields)
        if c.get("episode_set") and key in seen and same(seen[key].get("_outcomes"), c.get("_outcomes")):
            continue
        seen.setdefault(key, c)
        kept.append(c)
    return kept, len(cells) - len(kept)


def paired(cell: dict, base: dict) -> bool:
    """Both cells ran the same episodes from the same random streams, kept them one by one, and
    have at least two."""
    a, b = cell.get("_outcomes"), base.get("_outcomes")
    return bool(a and b and cell.get("episode_set") and cell.get("episode_set") == base.get("episode_set")
                and len(a["success"]) == len(b["success"]) >= 2)


def versus(cell: dict, base: dict) -> dict:
    """cell - base, each [d, lo, hi]: success and mean max reward (where both have one), paired
    episode by episode where `paired` (Newcombe's paired interval; the paired differences' normal
    interval), else as independent samples (Newcombe's hybrid score interval; the two normal
    intervals' half-widths combined); and whether the cell's value lies inside the base's 95%
    interval."""
    from aloha_jax.utils import stats

    if paired(cell, base):
        a, b = cell["_outcomes"], base["_outcomes"]
        out = {"paired": True, "success": list(stats.paired_difference_interval(a["success"], b["success"])),
               "success_inside": base["success_ci95"][0] <= cell["success_rate"] <= base["success_ci95"][1]}
        if "max_reward" in a and "max_reward" in b and np.all(np.isfinite(a["max_reward"])) \
                and np.all(np.isfinite(b["max_reward"])):  # a NaN episode has no reward to pair
            lo, hi = base["mean_max_reward_ci95"]
            out.update(mean_max_reward=list(stats.paired_mean_interval(a["max_reward"], b["max_reward"])),
                       mean_max_reward_inside=lo <= cell["mean_max_reward"] <= hi)
        return out
    count = lambda c: round(c["success_rate"] * c["episodes"])
    out = {"paired": False,
           "success": list(stats.difference_interval(count(cell), cell["episodes"], count(base), base["episodes"])),
           "success_inside": base["success_ci95"][0] <= cell["success_rate"] <= base["success_ci95"][1]}
    finite = lambda c: c.get("mean_max_reward_ci95") and all(math.isfinite(x) for x in c["mean_max_reward_ci95"])
    if finite(cell) and finite(base):
        d = cell["mean_max_reward"] - base["mean_max_reward"]
        half = lambda c: (c["mean_max_reward_ci95"][1] - c["mean_max_reward_ci95"][0]) / 2
        h = (half(cell) ** 2 + half(base) ** 2) ** 0.5
        lo, hi = base["mean_max_reward_ci95"]
        out.update(mean_max_reward=[d, d - h, d + h], mean_max_reward_inside=lo <= cell["mean_max_reward"] <= hi)
    return out


def compare(cells: list[dict], field: str, baseline: str, keys=()) -> list[dict]:
    """The cells, each whose `field` is not `baseline` (compared as text; several joined by '+')
    with `versus` its baseline cell: the one that agrees on MATCH and `keys` (less `field`).
    Several baselines are joined by ',' (decoder=closed_loop,open_loop). A decoder's action
    horizon is its own: against one decoder baseline every decoder is compared whatever its
    horizon (each fixed chunk and a gate against the best fixed chunk); among several it picks
    the baseline (closed-loop decoders against closed_loop, BID open loop against open_loop)."""
    lacking = sum(field not in c for c in cells)
    if lacking:
        raise ValueError(f"--compare: {lacking} of {len(cells)} cells have no field {field!r}")
    values = {str(c.get(field)) for c in cells}
    names = {baseline} if baseline in values else set(baseline.split(","))  # 'pose+obs' is one setting
    own = {field} | ({"action_horizon"} if field == "decoder" and len(names) == 1 else set())
    match = [k for k in (*MATCH, *keys) if k not in own]
    key = lambda c: tuple(c.get(k, "nominal" if k == "setting" else None) for k in match)
    bases = {}
    for c in cells:
        if str(c.get(field)) in names:
            if key(c) in bases:
                raise ValueError(f"--compare: two baseline cells ({field}={baseline}) at {dict(zip(match, key(c)))}")
            bases[key(c)] = c
    if not bases:
        raise ValueError(f"--compare: no cell has {field}={baseline}; its values: "
                         f"{sorted({str(c.get(field)) for c in cells})}")
    out = []
    for c in cells:
        if str(c.get(field)) not in names:
            if key(c) not in bases:
                raise ValueError(f"--compare: no baseline cell ({field}={baseline}) at {dict(zip(match, key(c)))}")
            base = bases[key(c)]
            c = {**c, "versus": {"field": field, "baseline": str(base[field]), **versus(c, base)}}
        out.append(c)
    return out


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


def _band(items, plot):
    """--band's (lo, hi), or None when it is empty."""
    if not items:
        return None
    if not plot:
        raise ValueError("--band: it shades the --plot, which is empty")
    try:
        lo, hi = (float(v) for v in items)
    except ValueError:
        lo = hi = None
    if lo is None or not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"--band={','.join(items)}: not LO,HI with 0 <= LO < HI <= 1 (e.g. 0.70,0.88)")
    return lo, hi


def main(argv):
    del argv
    from aloha_jax.eval import report
    from aloha_jax.utils import io

    keys = {}
    for item in FLAGS.keys:
        name, sep, dotted = item.partition("=")
        if not sep or not name or not dotted:
            raise ValueError(f"--keys: {item!r} is not NAME=dotted.key (e.g. chunk=policy.horizon)")
        keys[name] = dotted
    plot = FLAGS.plot.split("+") if FLAGS.plot else []
    if any(k not in keys for k in plot):
        raise ValueError(f"--plot={FLAGS.plot}: not one of the --keys names {sorted(keys)}")
    band = _band(FLAGS.band, plot)
    sweeps = []
    for folder in FLAGS.sweeps:
        path = os.path.join(folder, "results.json")
        if not os.path.isfile(path):
            raise ValueError(f"--sweeps: {path} is missing (written by experiments.sweep)")
        sweep = io.read_json(path)
        if not sweep.get("complete") and not FLAGS.partial:
            raise ValueError(f"--sweeps: {path} is a sweep that did not finish (complete: false); "
                             "--partial merges the cells it has")
        if "-dirty" in str(sweep.get("git_commit")) and not FLAGS.allow_dirty:
            raise ValueError(f"--sweeps: {path} ran on a tree with uncommitted changes ({sweep['git_commit']}); "
                             "rerun it from a commit, or --allow_dirty merges it under that name")
        sweeps.append(sweep)
    outcomes = ([report.read_outcomes(folder, s["cells"]) for folder, s in zip(FLAGS.sweeps, sweeps)]
                if FLAGS.compare else None)
    cells, repeats = drop_repeats(merge(sweeps, FLAGS.sweeps, keys, outcomes))
    if FLAGS.compare:
        field, sep, baseline = FLAGS.compare.partition("=")
        if not sep or not field or not baseline:
            raise ValueError(f"--compare: {FLAGS.compare!r} is not FIELD=BASELINE (e.g. dtype=float32)")
        cells = compare(cells, field, baseline, tuple(keys))
    config = {**shared(sweeps), "sweeps": FLAGS.sweeps, "keys": keys, "compare": FLAGS.compare,
              "command": cli.command(),
              "sweep_commits": [s["git_commit"] for s in sweeps], "sweep_cards": [s.get("card") for s in sweeps],
              "repeated_cells": repeats,
              "incomplete_sweeps": [f for f, s in zip(FLAGS.sweeps, sweeps) if not s.get("complete")]}
    cells = [{k: v for k, v in c.items() if k != "_outcomes"} for c in cells]
    # a merged table is what a page publishes: its paths are the repository's, not the machines'
    io.write_result(os.path.join(FLAGS.workdir, "results.json"),
                    {"config": config, "git_commit": io.git_commit(), "cells": cells})
    if plot:
        report.plot_by_key(cells, plot, os.path.join(FLAGS.workdir, f"by_{'_'.join(plot)}.png"),
                           f"{config.get('env', '')} by {' / '.join(plot)}", band=band)
    for c in cells:
        lo, hi = c["success_ci95"]
        tags = " ".join(f"{k}={c[k]}" for k in keys)
        vs = c.get("versus")
        diff = (f"; {vs['field']} {c[vs['field']]} - {vs['baseline']}: {vs['success'][0]:+.3f} "
                f"[{vs['success'][1]:+.3f}, {vs['success'][2]:+.3f}]{' paired' if vs['paired'] else ''}" if vs else "")
        print(f"{tags} {c['decoder']} noise {c['noise']:g}: {c['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] "
              f"({c['episodes']} episodes, {c['checkpoint']}){diff}")
    return 0


if __name__ == "__main__":
    cli.run(main)
