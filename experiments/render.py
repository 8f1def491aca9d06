"""Renders one episode to a GIF or an MP4.

    python -m experiments.render --env=aloha_transfer_cube --demos=DEMOS --episode=0 --workdir=OUT
    python -m experiments.render --env=pusht --episode=3 --workdir=OUT      # a fresh expert episode

A stored episode comes from DEMOS/demos.npz (written by experiments.generate_demos); without
--demos the task's expert rolls episode K of --seed out anew (the same episode generate_demos
would attempt with that seed). ALOHA frames come from mujoco.Renderer (MUJOCO_GL=egl on a GPU
machine, MUJOCO_GL=osmesa on a CPU one); Push-T frames from its JAX renderer. Writes
OUT/episode_K.gif (or --out, a .gif or .mp4 path).
"""

from __future__ import annotations

import os

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("env", "pusht", "environment name (envs.ALL_ENVS)")
flags.DEFINE_string("demos", None, "a generate_demos folder to read the episode from (absent: a fresh expert episode)")
flags.DEFINE_string("workdir", None, "output folder", required=True)
flags.DEFINE_integer("episode", 0, "episode index (stored: kept-episode index; fresh: attempt index)", lower_bound=0)
flags.DEFINE_integer("seed", None, "first episode seed of a fresh episode, the episode-seed set: attempt i starts from "
                     "utils.seeds.episode_seeds(seed, n)[i] (absent: 0, generate_demos' own)", lower_bound=0)
flags.DEFINE_string("out", None, "output file (.gif or .mp4; absent: WORKDIR/episode_K.gif)")
flags.DEFINE_string("camera", "angle", "MuJoCo camera (ALOHA)")
flags.DEFINE_integer("size", 256, "frame height in pixels (ALOHA width is 4/3 of it)", lower_bound=8)


def _episode_states(env_name, env):
    """-> (states [T, ...], initial_state [...]) of the chosen episode."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from aloha_jax import experts
    from aloha_jax.data import demos

    if FLAGS.demos:
        data = demos.load(FLAGS.demos)
        n = len(data["episode_ends"])
        if not FLAGS.episode < n:
            raise ValueError(f"--episode={FLAGS.episode} out of range: {FLAGS.demos} has {n} episodes (0..{n - 1})")
        rows = data["episode_index"] == FLAGS.episode
        return data["state"][rows], data["initial_state"][FLAGS.episode]
    from aloha_jax.utils.seeds import episode_seeds

    seeds = episode_seeds(FLAGS.seed or 0, FLAGS.episode + 1)[FLAGS.episode:]
    rollout = demos.make_rollout(env, experts.make(env_name, env), int(env.config.episode_length))
    traj = jax.device_get(rollout(jnp.asarray(seeds)))
    length = int(traj["length"][0])
    print(f"fresh episode {FLAGS.episode} (seed {seeds[0]}): success={bool(traj['succeeded'][0])}, {length} steps")
    return np.asarray(traj["state"][0, :length]), np.asarray(traj["initial_state"][0])


def _write(frames, path, fps):
    from aloha_jax.utils import io, video

    if path.endswith(".mp4"):
        video.write_mp4(path, frames, fps)
        return
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    with io.atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(round(1000 / fps)), loop=0)


def main(argv):
    del argv
    import envs

    out = FLAGS.out or os.path.join(FLAGS.workdir, f"episode_{FLAGS.episode}.gif")
    if not out.endswith((".gif", ".mp4")):
        raise ValueError(f"--out must end in .gif or .mp4, got {out!r}")
    if FLAGS.demos:  # a stored episode is drawn in the env that recorded it
        from aloha_jax.data import demos

        recorded = demos.load_meta(FLAGS.demos).get("env", FLAGS.env)
        if recorded != FLAGS.env:
            raise ValueError(f"--demos={FLAGS.demos} holds {recorded} episodes, --env={FLAGS.env}; give --env={recorded}")
    env = envs.load(FLAGS.env)
    states, initial_state = _episode_states(FLAGS.env, env)
    from aloha_jax.eval import videos

    frames = videos.frames(env, states, FLAGS.size, initial_state, FLAGS.camera)
    _write(frames, out, fps=1.0 / env.dt)
    print(f"wrote {len(frames)} frames to {out}")
    return 0


if __name__ == "__main__":
    cli.run(main)
