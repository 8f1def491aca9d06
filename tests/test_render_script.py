"""experiments.render on small stored episodes (Push-T: JAX renderer; ALOHA: mujoco.Renderer)."""

import os
import subprocess
import sys

import jax
import numpy as np
import pytest
from PIL import Image

from aloha_jax.data import demos
from conftest import jitted

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _store(workdir, env_name, n_steps=3):
    """A real (if short) episode: states from reset and a few held-still steps."""
    env, reset, step = jitted(env_name)
    state = reset(jax.random.PRNGKey(0))
    base = env.unwrapped
    rows, obs, actions = [], [], []
    # Push-T: the agent heads 60 px to the right; ALOHA: the arms hold the start pose (the
    # objects settle). Frames must differ: a GIF merges identical neighbours.
    action = np.asarray(state.obs[: env.action_size]) if env_name != "pusht" else np.asarray(state.obs[:2]) + [60.0, 0.0]
    for _ in range(n_steps):
        rows.append(np.asarray(base.state_vector(state.data)))
        obs.append(np.asarray(state.obs))
        actions.append(action)
        state = step(state, action)
    arrays = {
        "obs": np.array(obs), "state": np.array(rows), "action": np.array(actions, np.float32),
        "reward": np.zeros(n_steps, np.float32), "success": np.zeros(n_steps, np.float32),
        "strategy": np.zeros(n_steps, np.int32), "episode_index": np.zeros(n_steps, np.int32),
        "step_index": np.arange(n_steps, dtype=np.int32), "episode_ends": np.array([n_steps]),
        "episode_seed": np.zeros(1, np.uint32), "initial_state": np.asarray(state.info["init_state"])[None],
        "episode_strategy": np.zeros(1, np.int32), "episode_length": np.array([n_steps], np.int32),
    }
    demos.write(str(workdir), arrays, {"env": env_name}, {"env": env_name})


def _render(*flags, gl="osmesa"):
    env = dict(os.environ, MUJOCO_GL=gl)
    return subprocess.run([sys.executable, "-m", "experiments.render", *flags], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("env_name", ["pusht", "aloha_transport_place"])
def test_render_stored_episode_to_gif(tmp_path, env_name):
    _store(tmp_path, env_name)
    res = _render(f"--env={env_name}", f"--demos={tmp_path}", f"--workdir={tmp_path}/out", "--episode=0", "--size=96")
    assert res.returncode == 0, res.stderr[-2000:]
    gif = Image.open(tmp_path / "out" / "episode_0.gif")
    assert gif.n_frames == 3
    frame = np.asarray(gif.convert("RGB"))
    assert frame.shape[0] == 96 and frame.std() > 10  # a picture, not a blank frame
