"""ALOHA camera images: warp's images against MuJoCo's OpenGL renderer, batching through vmap,
and pixel observations on every task."""

from __future__ import annotations

import re

import jax
import numpy as np
import pytest

import envs
from envs.aloha.constants import CAMERAS
from envs.cameras import Cameras

MODEL_CAMERAS = tuple(CAMERAS.values())


@pytest.fixture(scope="module")
def moved_states(cube):
    """Three transfer-cube episodes 15 steps after reset under different random joint targets
    (states [3]), so that arms, wrists and grippers sit where no two episodes agree."""
    env, _, _ = cube
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 3))
    rng = np.random.default_rng(0)
    action = states.obs[:, :14] + rng.uniform(-0.3, 0.3, (3, 14)).astype(np.float32)
    step = jax.jit(jax.vmap(env.step))
    for _ in range(15):
        states = step(states, action)
    return env, states


def _mean_abs(a, b) -> float:
    return float(np.abs(np.asarray(a, np.int32) - np.asarray(b, np.int32)).mean())


def test_warp_images_match_opengl(moved_states):
    """Per camera and episode, warp's image is within 4 / 255 (mean absolute difference) of
    mujoco.Renderer's at 64 x 64 (edges: OpenGL multisamples, warp casts one ray a pixel), and at
    most 0.6 of the difference to another episode's image; at 480 x 640, within 1.5 / 255."""
    env, states = moved_states
    for size, bound in (((64, 64), 4.0), ((480, 640), 1.5)):
        n = 3 if size == (64, 64) else 1
        data = jax.tree.map(lambda x: x[:n], states.data)
        warp = jax.jit(jax.vmap(Cameras(env.mj_model, MODEL_CAMERAS, size, backend="warp")))(data)
        gl = jax.jit(jax.vmap(Cameras(env.mj_model, MODEL_CAMERAS, size, backend="classic")))(data)
        for cam in MODEL_CAMERAS:
            assert warp[cam].shape == (n, *size, 3) and warp[cam].dtype == np.uint8
            for i in range(n):
                same = _mean_abs(warp[cam][i], gl[cam][i])
                assert same < bound, (cam, size, i, same)
                if n > 1:
                    other = _mean_abs(warp[cam][i], gl[cam][(i + 1) % n])
                    assert same < 0.6 * other, (cam, i, same, other)


def test_vmap_renders_each_episode_as_alone(moved_states):
    """A batch of 3, the same batch under two nested vmaps, and a batch of 2 from the same
    Cameras (a render context per batch size) each give every episode its own images."""
    env, states = moved_states
    cams = Cameras(env.mj_model, ("top", "left/wrist"), (32, 40), backend="warp")
    alone = [jax.jit(cams)(jax.tree.map(lambda x: x[i], states.data)) for i in range(3)]
    batch = jax.jit(jax.vmap(cams))(states.data)
    nested = jax.jit(jax.vmap(jax.vmap(cams)))(jax.tree.map(lambda x: x.reshape((1, 3) + x.shape[1:]), states.data))
    pair = jax.jit(jax.vmap(cams))(jax.tree.map(lambda x: x[1:], states.data))
    for cam in cams.cameras:
        for i in range(3):
            np.testing.assert_array_equal(batch[cam][i], alone[i][cam])
            np.testing.assert_array_equal(nested[cam][0, i], alone[i][cam])
        np.testing.assert_array_equal(pair[cam], batch[cam][1:])
        assert _mean_abs(alone[0][cam], alone[1][cam]) > 0.5  # the episodes' images do differ


# Colour of each task's objects in the top view: (name, rgb test) and the fewest pixels expected.
_OBJECTS = {
    "aloha_transfer_cube": {"red cube": (lambda r, g, b: (r > 120) & (g < 50) & (b < 50), 4)},
    "aloha_insertion": {"red peg and pin": (lambda r, g, b: (r > 120) & (g < 50) & (b < 50), 4),
                        "blue socket": (lambda r, g, b: (b > 120) & (r < 50) & (g < 50), 8)},
    "aloha_transport_place": {"orange bar": (lambda r, g, b: (r > 150) & (g > 100) & (g < 220) & (b < 80), 8),
                              "green goal": (lambda r, g, b: (g > 150) & (r < 150) & (b < 150), 20)},
}


@pytest.mark.parametrize("task", sorted(_OBJECTS))
def test_pixel_observations_every_task(task):
    """obs_type pixels_agent_pos: gym-aloha's layout, uint8 images of the named cameras, agent_pos
    = the 14 joint positions; the task's objects show in the top view where reset put them."""
    cams = ("top", "left_wrist", "right_wrist")
    env = envs.load(task, obs_type="pixels_agent_pos", cameras=cams, image_size=(72, 96))
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert set(state.obs) == {"pixels", "agent_pos"} and set(state.obs["pixels"]) == set(cams)
    for cam in cams:
        assert state.obs["pixels"][cam].shape == (72, 96, 3) and state.obs["pixels"][cam].dtype == np.uint8
    np.testing.assert_allclose(state.obs["agent_pos"], env.robot_qpos(state.data), atol=1e-6)
    img = np.asarray(state.obs["pixels"]["top"], np.int32)
    for name, (is_colour, fewest) in _OBJECTS[task].items():
        count = int(is_colour(img[..., 0], img[..., 1], img[..., 2]).sum())
        assert count >= fewest, (task, name, count)
    assert env.observation_size == {"agent_pos": 14, "pixels": {c: (72, 96, 3) for c in cams}}


def test_pixels_obs_type_and_bad_camera_settings():
    """obs_type pixels is {camera: image}; bad cameras, sizes and renderers fail at load with one
    line naming the setting and what is valid."""
    env = envs.load("aloha_transfer_cube", obs_type="pixels", cameras=("angle",), image_size=(24, 32))
    assert env.observation_size == {"angle": (24, 32, 3)}
    for overrides, message in (({"cameras": ("top", "front")}, "cameras: unknown ['front']"),
                               ({"cameras": ()}, "cameras: unknown (none given)"),
                               ({"cameras": ("top", "top")}, "names a camera twice"),
                               ({"image_size": (0, 64)}, "image_size must be (height, width), each >= 1"),
                               ({"renderer": "vulkan"}, "unknown renderer 'vulkan'"),
                               ({"renderer": "classic", "image_size": (720, 1280)},
                                "image_size (720, 1280) exceeds the model's offscreen buffer (480, 640)")):
        with pytest.raises(ValueError, match=re.escape(message)):
            envs.load("aloha_transfer_cube", obs_type="pixels", **overrides)
