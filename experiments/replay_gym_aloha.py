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

import numpy as np
from absl import flags

from aloha_jax.utils import io
from aloha_jax.utils.replay import ARM_INDEX, GRIPPER_INDEX, TASKS, first_success, load_demos, plot, summarize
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


if __name__ == "__main__":
    cli.run(main)
