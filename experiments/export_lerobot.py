"""Writes stored demonstrations as a LeRobotDataset (codebase v3.0), which LeRobot's
`LeRobotDataset(repo_id, root=OUT)` reads and trains on.

    python -m experiments.export_lerobot --demos=DEMOS --out=OUT

DEMOS is a generate_demos folder; OUT must be new or empty. Image observations become MP4
videos (H.264). See `aloha_jax.data.lerobot` for how our arrays map to LeRobot's features.
"""

from __future__ import annotations

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("demos", None, "a generate_demos folder", required=True)
flags.DEFINE_string("workdir", None, "output folder of the dataset (new or empty)", required=True)
flags.DEFINE_string("task", "", "the task's instruction (default: the env's)")



def main(argv):
    del argv
    import envs
    from aloha_jax import gym
    from aloha_jax.data import demos, lerobot

    meta = demos.load_meta(FLAGS.demos)
    if not meta:
        demos.load(FLAGS.demos)  # a missing or corrupt dataset says so
    name = meta.get("env")
    if name not in envs.ALL_ENVS:
        raise ValueError(f"--demos={FLAGS.demos}: its meta.json names no known env ({name!r}); "
                         "export a generate_demos folder")
    env = envs.load(name, **meta.get("env_config", {}))
    fps = 1.0 / env.dt
    fps = int(round(fps)) if abs(fps - round(fps)) < 1e-6 else fps  # LeRobot's fps is an int where it can be
    info = lerobot.export(FLAGS.demos, FLAGS.workdir, fps=fps, task=FLAGS.task or gym.TASKS.get(name, name),
                          robot_type="pusht" if name == "pusht" else "aloha")
    videos = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    print(f"wrote {info['total_episodes']} episodes, {info['total_frames']} frames at {info['fps']:g} fps"
          f"{', videos ' + ', '.join(videos) if videos else ''} -> {FLAGS.workdir}")
    return 0


if __name__ == "__main__":
    cli.run(main)
