"""Replays expert demonstrations in gym-aloha's scenes and reports how closely they agree.

The demos of `experiments.generate_demos` (ALOHA tasks, obs_type state or qpos_object) hold each
episode's initial object poses and its joint-target actions. This script puts the same objects
in gym-aloha's scene (the ACT / LeRobot simulation: dm_control, mujoco 3.x), executes the same
actions open loop and prints, per task, the success agreement (within the episode and within
gym-aloha's registered 300 steps) and the tracking error of the joints and the objects.

It runs in its own environment, since gym-aloha pins mujoco 3.x; of this project it imports only
the JAX-free `experiments.cli` and `aloha_jax.utils.io`, so run it from the project root:

    python -m venv /tmp/gym_aloha && /tmp/gym_aloha/bin/pip install gym-aloha==0.1.5 absl-py matplotlib
    /tmp/gym_aloha/bin/python -m experiments.replay_gym_aloha --demos=workdir/demos/cube,workdir/demos/insertion \
        --episodes=30 --out=workdir/replay/results.json

Each demos folder is one row of the output: its task, env and expert settings, the success
counts with Wilson intervals, the agreement, the error statistics and every episode's figures.
"""

from __future__ import annotations

import json
import os

import numpy as np
from absl import flags

from aloha_jax.utils import io, stats
from experiments import cli

flags.DEFINE_list("demos", None, "demos folders written by experiments.generate_demos (ALOHA tasks), one row each",
                  required=True)
flags.DEFINE_integer("episodes", 30, "episodes to replay per folder (the first ones)", lower_bound=1)
flags.DEFINE_integer("within", 300, "also report success within this many steps (gym-aloha's limit)", lower_bound=1)
flags.DEFINE_string("out", None, "JSON file to write the figures to (absent: print only)")
flags.DEFINE_string("plot", None, "PNG file to draw the rows to: success in each simulator, the objects' worst error "
                    "(needs matplotlib; absent: no plot)")
flags.DEFINE_bool("progress", True, "print each episode's line as it is replayed")
FLAGS = flags.FLAGS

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


def replay(physics, task, sim, initial_state, actions, n_sub):
    """One episode open loop -> (joints [T, 14], objects [T, 7 n] before each action, rewards [T] after)."""
    sim.BOX_POSE[0] = initial_state
    task.initialize_episode(physics)
    joints, objects, rewards = [], [], []
    for a in actions:
        joints.append(task.get_qpos(physics))
        objects.append(physics.data.qpos[16:].copy())
        task.before_step(a, physics)
        for _ in range(n_sub):
            physics.step()
        task.after_step(physics)
        rewards.append(task.get_reward(physics))
    return np.array(joints), np.array(objects), np.array(rewards)


def first_success(rewards, max_reward):
    """The 1-based step at which `rewards` first reach `max_reward` (None: never)."""
    hit = np.flatnonzero(np.asarray(rewards) >= max_reward)
    return int(hit[0]) + 1 if hit.size else None


def main(argv):
    del argv
    from importlib import metadata

    folders = [(f, *load_demos(f)) for f in FLAGS.demos]  # every folder checked before any replay
    rows = [replay_folder(folder, meta, d, FLAGS.episodes, FLAGS.within) for folder, meta, d in folders]
    versions = ", ".join(f"{p} {metadata.version(p)}" for p in ("gym-aloha", "mujoco", "dm_control"))
    result = {"replayer": versions, "command": cli.command(), "git_commit": io.git_commit(), "card": io.card(),
              "rows": rows}
    for row in rows:
        print(json.dumps({k: v for k, v in row.items() if k != "episodes_detail"}, indent=1))
    if FLAGS.out:
        io.write_result(FLAGS.out, result)
    if FLAGS.plot:
        plot(rows, FLAGS.plot)
    return 0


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


def replay_folder(folder: str, meta: dict, d, episodes: int, within: int) -> dict:
    """The first `episodes` episodes of one demos folder replayed in gym-aloha's scene of its task
    -> the folder's row (`summarize`, with the demos' task, settings and commit)."""
    from dm_control import mujoco
    from gym_aloha.constants import ASSETS_DIR, DT
    from gym_aloha.tasks import sim

    arm, grippers = list(ARM_INDEX), list(GRIPPER_INDEX)
    xml, task_name, n_obj = TASKS[meta["env"]]
    physics = mujoco.Physics.from_xml_path(str(ASSETS_DIR / xml))
    task = getattr(sim, task_name)()
    n_sub = int(round(DT / physics.timestep()))
    ends = np.asarray(d["episode_ends"])
    starts = np.concatenate([[0], ends[:-1]])
    rows = []
    for e in range(min(episodes, len(ends))):
        sl = slice(int(starts[e]), int(ends[e]))
        obs, act = d["obs"][sl], d["action"][sl]
        joints, objects, rewards = replay(physics, task, sim, d["initial_state"][e].astype(np.float64), act, n_sub)
        ours_objects, err = obs[:, -7 * n_obj:], np.abs(joints - obs[:, :14])
        pos = lambda o: o.reshape(len(o), n_obj, 7)[:, :, :3]
        ours_success = first_success(d["success"][sl], 1)
        rows.append({"episode": e, "steps": len(act), "ours_success_step": ours_success,
                     "gym_success_step": first_success(rewards, task.max_reward),
                     "arm_joint_err_max_rad": float(np.max(err[:, arm])), "arm_joint_err_mean_rad": float(np.mean(err[:, arm])),
                     "gripper_err_max": float(np.max(err[:, grippers])),
                     "object_err_max_m": float(np.max(np.linalg.norm(pos(objects) - pos(ours_objects), axis=-1))),
                     "object_err_final_m": float(np.max(np.linalg.norm(pos(objects)[-1] - pos(ours_objects)[-1], axis=-1)))})
        if FLAGS.progress:
            print(f"{folder} episode {e}: ours {ours_success}, gym-aloha {rows[-1]['gym_success_step']} (first success "
                  f"step); arm joints max err {rows[-1]['arm_joint_err_max_rad']:.4f} rad, objects max err "
                  f"{rows[-1]['object_err_max_m'] * 1e3:.1f} mm")
    return {"task": meta["env"], "demos": folder, "demos_git_commit": meta.get("git_commit"),
            "env_config": meta["env_config"], "expert_config": meta.get("expert_config"), **summarize(rows, within)}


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


if __name__ == "__main__":
    cli.run(main)
