"""Reports of evaluations: per-episode arrays -> summaries with 95% intervals, the sweep's
Markdown table, CSV / JSON files and plots, and the chunk-size statistics of the adaptive gate.
Everything here reads numpy results; nothing runs a rollout."""

from __future__ import annotations

import csv
import io as stdio
import os

import numpy as np

from aloha_jax.utils import io, stats


def summarize(result: dict, within: tuple[int, ...] = (), dt: float = 0.0) -> dict:
    """Per-episode arrays [E] -> success rate with its Wilson 95% interval, NaN episodes, the
    mean of every max metric with its 95% interval (`stats.mean_interval`), for each step
    limit w of `within` the success within w steps (`success_within_w`, with its interval), and
    with the control period `dt` (s) the successful episodes' completion time (`mean_time_s`,
    `std_time_s`: the adaptive-chunking seed's "32.2 +- 2.3 s")."""
    n = int(len(result["success"]))
    k = int(np.sum(result["success"] > 0.5))
    out = {"episodes": n, "successes": k, "success_rate": k / n, "success_ci95": list(stats.wilson_interval(k, n)),
           "nan_episodes": int(np.sum(result["nan"] > 0))}
    for key, v in result.items():
        if key.startswith("max_") and np.ndim(v) == 1:
            m, lo, hi = stats.mean_interval(v)
            out[f"mean_{key}"], out[f"mean_{key}_ci95"] = m, [lo, hi]
    solved = result["success"] > 0.5
    for w in within:
        k_w = int(np.sum(solved & (result["steps_to_success"] <= w)))
        out[f"success_within_{w}"], out[f"success_within_{w}_ci95"] = k_w / n, list(stats.wilson_interval(k_w, n))
    out["mean_steps_to_success"] = float(np.mean(result["steps_to_success"][solved])) if k else None
    if dt > 0:
        times = result["steps_to_success"][solved] * dt
        out["mean_time_s"], out["std_time_s"] = (float(np.mean(times)), float(np.std(times))) if k else (None, None)
    return out


def format_summary(env_name: str, s: dict) -> str:
    """One line: the run's success with its interval, the max metrics, NaN episodes and rate."""
    lo, hi = s["success_ci95"]
    extra = "".join(f", {k} {v:.3f} (95% CI {s[k + '_ci95'][0]:.3f}-{s[k + '_ci95'][1]:.3f})"
                    for k, v in s.items() if k.startswith("mean_max_") and not k.endswith("_ci95"))
    extra += "".join(f", within {k.rsplit('_', 1)[1]} steps {v:.3f} (95% CI {s[k + '_ci95'][0]:.3f}-"
                     f"{s[k + '_ci95'][1]:.3f})" for k, v in s.items()
                     if k.startswith("success_within_") and not k.endswith("_ci95"))
    return (f"{env_name} [{s['decoder']}, step {s['checkpoint_step']}]: success {s['successes']}/{s['episodes']}"
            f" = {s['success_rate']:.3f} (95% CI {lo:.3f}-{hi:.3f}){extra}; NaN episodes {s['nan_episodes']};"
            f" {s['episodes_per_s']:.1f} episodes/s"
            + overlap_note(s.get("train_seed_overlap", 0)))


def overlap_note(overlap: int | None) -> str:
    """The warning where evaluation episodes start from training demos' initial states (None: the
    run does not record its demos' seeds, so it cannot be told)."""
    if overlap is None:
        return "; unknown how many episodes start from training demos' initial states (the run records no demo seeds)"
    return f"; warning: {overlap} episodes start from training demos' initial states" if overlap else ""


def series(cells) -> list[tuple[str, dict]]:
    """One (label, {noise: cell}) per decoder and robustness setting, in the cells' order; the
    label names the setting only where the cells hold several."""
    keys = list(dict.fromkeys((c["decoder"], c.get("setting", "nominal")) for c in cells))
    several = len({s for _, s in keys}) > 1
    return [(f"{name} [{setting}]" if several else name,
             {c["noise"]: c for c in cells if (c["decoder"], c.get("setting", "nominal")) == (name, setting)})
            for name, setting in keys]


def table(cells, noise) -> str:
    """Markdown: one row per decoder (and robustness setting, where there are several), one column
    per noise level: 'success [lo, hi] / mean max reward'."""
    lines = ["| decoder | " + " | ".join(f"noise {n:g}" for n in noise) + " |", "|---|" + "---:|" * len(noise)]
    for label, by_noise in series(cells):
        row = [f"{c['success_rate']:.3f} [{c['success_ci95'][0]:.3f}, {c['success_ci95'][1]:.3f}] / "
               f"{c['mean_max_reward']:.3f}" for c in (by_noise[n] for n in noise)]
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines)


CSV_COLUMNS = ["decoder", "setting", "noise", "episodes", "success_rate", "success_lo", "success_hi",
               "mean_max_reward", "wall_s"]


EPISODES_FILE = "episodes.npz"


def write_sweep(workdir: str, cells: list, config: dict, commit: str, complete: bool, card: str) -> None:
    """workdir/results.csv, episodes.npz (each cell's per-episode "outcomes" as `cell<i>.<name>`
    arrays; the JSON cell names its prefix) and results.json ({"config", "git_commit", "card",
    "complete", "cells"}; `card`: the device, `io.card()`), each atomically;
    `complete` is false until every cell ran, so a sweep stopped early keeps the cells it finished."""
    arrays = {f"cell{i}.{k}": v for i, c in enumerate(cells) for k, v in c.get("outcomes", {}).items()}
    cells = [{**{k: v for k, v in c.items() if k != "outcomes"},
              **({"outcomes": f"{EPISODES_FILE}:cell{i}"} if c.get("outcomes") else {})} for i, c in enumerate(cells)]
    if arrays:
        io.write_npz(os.path.join(workdir, EPISODES_FILE), arrays, compress=True)
    buf = stdio.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_COLUMNS)
    for c in cells:
        w.writerow([c["decoder"], c["setting"], c["noise"], c["episodes"], f"{c['success_rate']:.4f}",
                    f"{c['success_ci95'][0]:.4f}", f"{c['success_ci95'][1]:.4f}", f"{c['mean_max_reward']:.4f}",
                    c["wall_s"]])
    with io.atomic_path(os.path.join(workdir, "results.csv")) as tmp:
        with open(tmp, "w") as f:
            f.write(buf.getvalue())
    io.write_result(os.path.join(workdir, "results.json"),
                    {"config": config, "git_commit": commit, "card": card, "complete": complete, "cells": cells})


def read_outcomes(workdir: str, cells: list) -> list[dict]:
    """Each cell's per-episode outcomes {name: [n]} from workdir/episodes.npz (None for a cell
    without them: sweeps written before they were kept); a ValueError names a corrupt file."""
    path = os.path.join(workdir, EPISODES_FILE)
    if not any(isinstance(c.get("outcomes"), str) for c in cells):
        return [None] * len(cells)
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as e:  # missing, truncated or foreign
        raise ValueError(f"cannot read per-episode outcomes {path}: {type(e).__name__}: {e}") from None
    out = []
    for c in cells:
        ref = c.get("outcomes")
        prefix = ref.split(":", 1)[1] + "." if isinstance(ref, str) else None
        out.append({k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)} if prefix else None)
    return out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> None:
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)


# What a plot can put on its y axis: each metric's cell field, its 95% interval's field and its label.
METRICS = {"success_rate": ("success_ci95", "success rate"),
           "mean_max_reward": ("mean_max_reward_ci95", "mean score (max reward)")}


def _rates(cs, metric: str = "success_rate") -> tuple[list, list]:
    """A metric of cells (success rate by default) and its 95% intervals as matplotlib's
    [below, above] error bars."""
    ci = METRICS[metric][0]
    y = [c[metric] for c in cs]
    return y, [[r - c[ci][0] for r, c in zip(y, cs)], [c[ci][1] - r for r, c in zip(y, cs)]]


def plot_success_vs_noise(cells, path: str, title: str, metric: str = "success_rate") -> None:
    """Success rate (or another of METRICS) against the noise level, one line per decoder (and
    setting), 95% error bars; with a single noise level, one bar per decoder."""
    if metric not in METRICS:
        raise ValueError(f"metric {metric!r}: not one of {sorted(METRICS)}")
    name = METRICS[metric][1]
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    lines = series(cells)
    if len({c["noise"] for c in cells}) == 1:
        cs = [next(iter(by_noise.values())) for _, by_noise in lines]
        y, err = _rates(cs, metric)
        ax.bar(range(len(cs)), y, yerr=err, capsize=4, color="tab:blue")
        many = len(cs) > 4  # slanted, so that long decoder names do not run into each other
        ax.set_xticks(range(len(cs)), [label for label, _ in lines], fontsize=8, rotation=30 if many else 0,
                      ha="right" if many else "center")
        ax.set_ylabel(f"{name} (95% CI), noise {cs[0]['noise']:g}")
        if metric == "success_rate":  # a reward's scale is the task's (ALOHA's runs to 4)
            ax.set_ylim(0, 1.02)
    else:
        for label, by_noise in lines:
            cs = [by_noise[n] for n in sorted(by_noise)]
            y, err = _rates(cs, metric)
            ax.errorbar([c["noise"] for c in cs], y, yerr=err, marker="o", capsize=3, label=label)
        ax.set_xlabel("action noise level")
        ax.set_ylabel(f"{name} (95% CI)")
        if metric == "success_rate":
            ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_by_key(cells, keys, path: str, title: str, band=None) -> None:
    """Mean max reward and success rate (95% intervals) against the cell fields `keys` (one name
    or several: their values joined by " / ", in the cells' order, as categories; a path shows
    its last part), one line per decoder, noise level and setting: e.g. a decoder's score against the
    demonstrations its policy learned from and how many. `band` (lo, hi), if given, is shaded on
    the mean max reward axis (a calibration's target)."""
    plt = _pyplot()
    keys = [keys] if isinstance(keys, str) else list(keys)
    tag = lambda c: " / ".join(os.path.basename(str(c[k])) for k in keys)
    values = list(dict.fromkeys(tag(c) for c in cells))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    group = lambda c: (c["decoder"], c["noise"], c.get("setting", "nominal"))
    for decoder, noise, setting in dict.fromkeys(group(c) for c in cells):
        cs = {tag(c): c for c in cells if group(c) == (decoder, noise, setting)}
        x = [i for i, v in enumerate(values) if v in cs]
        row = [cs[values[i]] for i in x]
        label = f"{decoder}, noise {noise:g}" + ("" if setting == "nominal" else f" [{setting}]")
        y, err = _rates(row)
        axes[1].errorbar(x, y, yerr=err, marker="o", capsize=3, label=label)
        m = [c["mean_max_reward"] for c in row]
        axes[0].errorbar(x, m, yerr=[[v - c["mean_max_reward_ci95"][0] for v, c in zip(m, row)],
                                     [c["mean_max_reward_ci95"][1] - v for v, c in zip(m, row)]],
                         marker="o", capsize=3, label=label)
    if band is not None:
        axes[0].axhspan(*band, color="0.85", zorder=0, label=f"band [{band[0]:g}, {band[1]:g}]")
    top = max([1.0] + [c["mean_max_reward_ci95"][1] for c in cells])  # staged rewards reach 4 (ALOHA)
    for ax, what, high in zip(axes, ("mean max reward (95% CI)", "success rate (95% CI)"), (top, 1.0)):
        ax.set_xticks(range(len(values)), values, fontsize=8, rotation=20, ha="right")
        ax.set_xlabel(" / ".join(keys))
        ax.set_ylabel(what)
        ax.set_ylim(-0.02 * high, 1.02 * high)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def staged(reward) -> bool:
    """Whether a reward takes whole-number stages (ALOHA's 0..4) rather than a continuous value
    (Push-T's coverage), judged from the rewards themselves so that no task is named."""
    return bool(np.all(reward == np.round(reward)))


def chunk_sizes_by_stage(chunk_size, reward, success_step, sizes) -> dict:
    """chunk_size, reward [E, T]; success_step [E] (T when never) -> {stage: {"steps", K: fraction}};
    a staged reward is its own stage, a continuous one is binned by tenths (0.8 = [0.8, 0.9)).
    Steps after an episode's first success are left out (the episode has stopped there)."""
    _, t = chunk_size.shape
    live = np.arange(t)[None, :] < success_step[:, None]
    stage = np.round(reward) if staged(reward) else np.floor(reward * 10) / 10
    out = {}
    for s in np.unique(stage[live]):
        k = chunk_size[live & (stage == s)]
        out[f"{s:g}"] = {"steps": int(k.size), **{str(size): round(float(np.mean(k == size)), 4) for size in sizes}}
    return out


def plot_chunk_sizes(traces: list[dict], sizes, path: str, title: str) -> None:
    """One row per episode: K_t and the reward over its steps up to success, the task's phases
    (a staged reward's stages, e.g. ALOHA's grasp / lift / transfer) shaded behind them.
    traces: [{"episode", "chunk_size" [T], "reward" [T], "success"}]."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(traces), 1, figsize=(8, 2.6 * len(traces)), squeeze=False)
    for ax, tr in zip(axes[:, 0], traces):
        k, reward = np.asarray(tr["chunk_size"]), np.asarray(tr["reward"])
        steps = np.arange(len(k))
        if staged(reward):  # shade each stretch of one stage
            cuts = np.flatnonzero(np.diff(reward)) + 1
            for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(k)]):
                ax.axvspan(lo, hi, color=plt.cm.Greens(0.1 + 0.08 * reward[lo]), lw=0)
                ax.text((lo + hi) / 2, max(sizes), f"stage {reward[lo]:g}", ha="center", va="bottom", fontsize=7)
        ax.step(steps, k, where="post", label="K_t (executed open loop)")
        ax.set_ylabel("chunk size K_t")
        ax.set_yticks(sizes)
        ax2 = ax.twinx()
        ax2.plot(steps, reward, color="tab:orange", alpha=0.7, label="reward")
        ax2.set_ylabel("reward (stage)" if staged(reward) else "reward")
        ax.set_title(f"episode {tr['episode']} ({'solved' if tr['success'] else 'not solved'})", fontsize=9)
    axes[-1, 0].set_xlabel("control step")
    fig.suptitle(title)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower left", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
