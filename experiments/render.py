"""Renders one episode to a GIF (or MP4, where imageio with ffmpeg is installed).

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
flags.DEFINE_string("demos", "", "a generate_demos folder to read the episode from (empty: a fresh expert episode)")
flags.DEFINE_string("workdir", None, "output folder", required=True)
flags.DEFINE_integer("episode", 0, "episode index (stored: kept-episode index; fresh: attempt index)", lower_bound=0)
flags.DEFINE_integer("seed", 0, "run seed of a fresh episode", lower_bound=0)
flags.DEFINE_string("out", "", "output path (.gif or .mp4); default OUT/episode_K.gif")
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
    seeds = demos.episode_seeds(FLAGS.seed, FLAGS.episode + 1)[FLAGS.episode:]
    rollout = demos.make_rollout(env, experts.make(env_name, env), int(env.config.episode_length))
    traj = jax.device_get(rollout(jnp.asarray(seeds)))
    length = int(traj["length"][0])
    print(f"fresh episode {FLAGS.episode} (seed {seeds[0]}): success={bool(traj['succeeded'][0])}, {length} steps")
    return np.asarray(traj["state"][0, :length]), np.asarray(traj["initial_state"][0])


def _frames_pusht(env, states):
    import jax
    import numpy as np

    from envs.pusht import render

    draw = jax.jit(jax.vmap(lambda s: render.render(s[:2], s[2:5], FLAGS.size, 2)))
    return list(np.asarray(draw(states)))


def _frames_mujoco(env, states, initial_state):
    import jax
    import mujoco
    import numpy as np

    model = env.mj_model
    first = jax.device_get(jax.jit(env.reset_to)(jax.random.PRNGKey(0), initial_state).data)
    data = mujoco.MjData(model)
    data.mocap_pos[:] = np.asarray(first.mocap_pos)  # e.g. the goal region
    data.mocap_quat[:] = np.asarray(first.mocap_quat)
    renderer = mujoco.Renderer(model, FLAGS.size, FLAGS.size * 4 // 3)
    frames = []
    try:
        for qpos in states:
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=FLAGS.camera)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def _write(frames, path, fps):
    from aloha_jax.utils import io

    if path.endswith(".gif"):
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        with io.atomic_path(path) as tmp:
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(round(1000 / fps)), loop=0)
    else:  # .mp4 (main checked the extension)
        try:
            import imageio.v2 as imageio
        except ImportError:
            raise ValueError("writing .mp4 needs imageio with ffmpeg (pip install imageio imageio-ffmpeg); "
                             "use a .gif path instead") from None
        with io.atomic_path(path) as tmp:
            imageio.mimwrite(tmp, frames, fps=fps, format="FFMPEG")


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
    frames = _frames_pusht(env, states) if FLAGS.env == "pusht" else _frames_mujoco(env, states, initial_state)
    _write(frames, out, fps=1.0 / env.dt)
    print(f"wrote {len(frames)} frames to {out}")
    return 0


if __name__ == "__main__":
    cli.run(main)
