"""The bookkeeping of a replay of our demos in a reference simulator (experiments.replay_gym_aloha,
which runs in gym-aloha's environment): which demos can be replayed, success counts with Wilson
intervals, agreement, error statistics, the plot. JAX-free, as that environment has no JAX."""

from __future__ import annotations

import os

import numpy as np

from aloha_jax.utils import io, stats

# our task -> (gym-aloha scene, its task class name, objects of 7 qpos each)
TASKS = {"aloha_transfer_cube": ("bimanual_viperx_transfer_cube.xml", "TransferCubeTask", 1),
         "aloha_insertion": ("bimanual_viperx_insertion.xml", "InsertionTask", 2)}
OBS_TYPES = ("state", "qpos_object")  # both start with the 14 normalised joint positions
# Of those 14: envs.aloha.constants' indices, written out because importing `envs` imports JAX,
# which this environment lacks (tests/test_replay_gym_aloha.py holds them equal).
ARM_INDEX, GRIPPER_INDEX = (*range(6), *range(7, 13)), (6, 13)


def load_demos(folder: str):
    """-> (meta dict, demos npz); a one-line ValueError for what cannot be replayed."""
    if not folder:
        raise ValueError("--demos: an empty folder name; pass demos folders separated by commas")
    meta_path, npz_path = os.path.join(folder, "meta.json"), os.path.join(folder, "demos.npz")
    if not (os.path.isfile(meta_path) and os.path.isfile(npz_path)):
        raise ValueError(f"--demos={folder}: no meta.json and demos.npz there (write them with experiments.generate_demos)")
    meta = io.read_json(meta_path)
    if meta["env"] not in TASKS:
        raise ValueError(f"--demos={folder}: task {meta['env']!r} has no gym-aloha scene; valid: {list(TASKS)}")
    if meta["env_config"]["obs_type"] not in OBS_TYPES:
        raise ValueError(f"--demos={folder}: obs_type {meta['env_config']['obs_type']!r}; replay needs one of {OBS_TYPES}")
    return meta, np.load(npz_path, allow_pickle=False)


def first_success(rewards, max_reward):
    """The 1-based step at which `rewards` first reach `max_reward` (None: never)."""
    hit = np.flatnonzero(np.asarray(rewards) >= max_reward)
    return int(hit[0]) + 1 if hit.size else None


def summarize(rows, within):
    """Success counts with their Wilson 95% intervals and the agreement (within the episode and
    within `within` steps), and the tracking errors' medians and maxima over the replayed
    episodes."""
    ok = lambda s, limit=None: s is not None and (limit is None or s <= limit)
    out = {"episodes": len(rows), "within": within}
    for tag, limit in (("", None), (f"_within_{within}", within)):
        ours = [ok(r["ours_success_step"], limit) for r in rows]
        gym = [ok(r["gym_success_step"], limit) for r in rows]
        for side, hits in (("ours", ours), ("gym", gym)):
            out[f"{side}_successes{tag}"] = int(sum(hits))
            out[f"{side}_successes{tag}_ci95"] = list(stats.wilson_interval(int(sum(hits)), len(rows)))
        out[f"agreement{tag}"] = float(np.mean(np.equal(ours, gym)))
    for key in ("arm_joint_err_max_rad", "arm_joint_err_mean_rad", "gripper_err_max", "object_err_max_m",
                "object_err_final_m"):
        v = np.array([r[key] for r in rows])
        out[f"{key}_median"], out[f"{key}_worst"] = float(np.median(v)), float(np.max(v))
    out["episodes_detail"] = rows
    return out


def plot(rows: list, path: str) -> None:
    """Per row (a demos folder): success in ours and in gym-aloha with Wilson 95% intervals, and the
    distribution over episodes of the objects' worst position error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{r['task'].removeprefix('aloha_')}\n({os.path.basename(os.path.normpath(r['demos']))})" for r in rows]
    x = np.arange(len(rows))
    fig, (left, right) = plt.subplots(1, 2, figsize=(5 + 2.2 * len(rows), 4))
    for offset, side, name in ((-0.2, "ours", "ours (MJX)"), (0.2, "gym", "replayed in gym-aloha")):
        rate = np.array([r[f"{side}_successes"] / r["episodes"] for r in rows])
        ci = np.array([r[f"{side}_successes_ci95"] for r in rows])
        left.bar(x + offset, rate, 0.4, yerr=[rate - ci[:, 0], ci[:, 1] - rate], capsize=4, label=name)
    left.set(xticks=x, xticklabels=labels, ylabel="success (whole episode)", ylim=(0, 1.05))
    left.legend(fontsize=8)
    right.boxplot([[e["object_err_max_m"] * 1e3 for e in r["episodes_detail"]] for r in rows])
    right.set(xticks=x + 1, xticklabels=labels, ylabel="max object position error (mm)")
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
