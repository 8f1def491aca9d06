"""The Gymnasium face: gym-pusht's spaces (against gym-pusht itself), a random-action loop, NEXT_STEP
autoreset, and the ALOHA face's names."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest

from aloha_jax import gym


def _reference_space(obs_type):
    warnings.filterwarnings("ignore")
    import gym_pusht  # noqa: F401

    return gymnasium.make("gym_pusht/PushT-v0", obs_type=obs_type).unwrapped


def _layout(space):
    if isinstance(space, gymnasium.spaces.Dict):
        return {k: _layout(v) for k, v in space.spaces.items()}
    return (space.shape, space.dtype, np.asarray(space.low).min(), np.asarray(space.high).max())


def test_pusht_spaces_are_gym_pushts():
    for obs_type in ("state", "environment_state_agent_pos", "pixels", "pixels_agent_pos"):
        ref, env = _reference_space(obs_type), gym.make("pusht", num_envs=3, obs_type=obs_type)
        assert _layout(env.single_observation_space) == _layout(ref.observation_space), obs_type
        assert _layout(env.single_action_space) == _layout(ref.action_space), obs_type
        assert env.max_episode_steps == 300 and env.metadata["render_fps"] == ref.metadata["render_fps"]


def test_pusht_random_action_loop():
    env = gym.make("pusht", num_envs=3, obs_type="pixels_agent_pos")
    assert isinstance(env, gymnasium.vector.VectorEnv)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and info["is_success"].shape == (3,)
    env.action_space.seed(0)
    for _ in range(4):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and obs["pixels"].std() > 10
        assert reward.shape == terminated.shape == truncated.shape == (3,) and reward.dtype == np.float64
        assert set(info) == {"is_success", "coverage"} and np.all((info["coverage"] >= 0) & (info["coverage"] <= 1))
    assert env.call("_max_episode_steps") == (300,) * 3 and env.get_attr("task")[0].startswith("Push the T")
    first, again = env.reset(seed=0)[0], env.reset(seed=[0, 1, 2], options={"any": True})[0]
    np.testing.assert_array_equal(first["agent_pos"], again["agent_pos"])  # a seed fixes the initial states
    assert not np.array_equal(env.reset(seed=1)[0]["agent_pos"], first["agent_pos"])


def test_next_step_autoreset_after_truncation():
    env = gym.make("pusht", num_envs=2, episode_length=3)
    obs0, _ = env.reset(seed=1)
    hold = obs0[:, :2].astype(np.float32)  # the agent stays where it is
    flags = [env.step(hold)[2:4] for _ in range(3)]
    assert not any(t.any() or u.any() for t, u in flags[:2]) and flags[2][1].all()  # truncated at step 3
    obs, reward, terminated, truncated, _ = env.step(hold)  # the reset step: action ignored
    assert not reward.any() and not terminated.any() and not truncated.any()
    assert not np.allclose(obs, obs0)  # new initial states
    assert not env.step(hold)[3].any()


def test_aloha_face_and_bad_input():
    env = gym.make("aloha_transfer_cube", num_envs=1)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"agent_pos", "environment_state"} and obs["agent_pos"].shape == (1, 14)
    assert obs["agent_pos"].dtype == np.float64 and env.single_action_space.shape == (14,)
    assert env.single_action_space.dtype == np.float32 and env.metadata["render_fps"] == 50
    assert env.observation_space.contains(obs) and obs["environment_state"].shape == (1, 7)  # cube position, quaternion
    with pytest.raises(ValueError, match="obs_type 'depth' is not one of aloha_transfer_cube's"):
        gym.make("aloha_transfer_cube", obs_type="depth")
    px = gym.make("aloha_transfer_cube", num_envs=2, obs_type="pixels_agent_pos", cameras=("top", "left_wrist"),
                  image_size=(24, 32))
    obs, _ = px.reset(seed=0)
    assert px.single_observation_space["pixels"]["left_wrist"].shape == (24, 32, 3)
    assert obs["pixels"]["top"].shape == (2, 24, 32, 3) and obs["pixels"]["top"].dtype == np.uint8
    assert obs["agent_pos"].shape == (2, 14) and px.observation_space.contains(obs)
    with pytest.raises(ValueError, match="unknown env 'cartpole'"):
        gym.make("cartpole")
    with pytest.raises(ValueError, match="actions have shape"):
        env.step(np.zeros((2, 14), np.float32))
