"""MJX Push-T against gym-pusht 0.1.8 (pymunk) from the same states and actions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest


def _run_both(pusht, reset_to, gym_env, init, actions):
    env, _, step = pusht
    obs_g, _ = gym_env.reset(options={"reset_to_state": np.asarray(init, np.float64)})
    state = reset_to(jax.random.PRNGKey(0), jnp.asarray(init, jnp.float32))
    gym_traj, mjx_traj = [obs_g], [np.asarray(state.obs)]
    for a in actions:
        obs_g, *_ = gym_env.step(np.asarray(a, np.float64))
        state = step(state, jnp.asarray(a, jnp.float32))
        gym_traj.append(obs_g)
        mjx_traj.append(np.asarray(state.obs))
    gym_traj, mjx_traj = np.array(gym_traj), np.array(mjx_traj)
    diff = gym_traj - mjx_traj
    diff[:, 4] = (diff[:, 4] + np.pi) % (2 * np.pi) - np.pi
    return gym_traj, mjx_traj, diff


def test_reset_to_reproduces_gym_pusht_quirk(pusht, pusht_reset_to, gym_pusht):
    """Position first, then angle about the centre of gravity: [.., 350, 300, 0.3] -> (363.3, 302.0)."""
    g, m, diff = _run_both(pusht, pusht_reset_to, gym_pusht, [100, 100, 350, 300, 0.3], [])
    np.testing.assert_allclose(m[0], [100, 100, 363.3, 302.0, 0.3], atol=0.05)
    assert np.abs(diff).max() < 1e-3


def test_agent_pd_motion_matches_gym_pusht(pusht, pusht_reset_to, gym_pusht):
    rng = np.random.default_rng(0)
    actions = rng.uniform(0, 512, (60, 2))
    # The T sits in the bottom-left corner; the agent stays right of x = 230, out of its reach.
    actions[:, 0] = np.maximum(actions[:, 0], 230)
    _, _, diff = _run_both(pusht, pusht_reset_to, gym_pusht, [300, 300, 70, 40, 0.0], actions)
    assert np.abs(diff[:, :2]).max() < 0.1
    assert np.abs(diff[:, 2:]).max() < 1e-3  # and the T was never touched


PUSHES = [  # (initial state, push target): contacts off the T's symmetry axis
    ([100, 300, 250, 300, 0.0], [400, 300]),
    ([230, 120, 256, 300, 0.0], [260, 420]),
    ([300, 420, 250, 250, 1.0], [200, 100]),  # ends against the bottom wall
    ([400, 330, 280, 250, -2.0], [150, 300]),
    ([380, 150, 260, 260, 2.5], [150, 330]),
]


@pytest.mark.parametrize("init,target", PUSHES)
def test_block_trajectory_matches_gym_pusht(pusht, pusht_reset_to, gym_pusht, init, target):
    a0 = np.asarray(init[:2], np.float64)
    actions = [a0 + (np.asarray(target) - a0) * min(1.0, (k + 1) / 20) for k in range(30)]
    g, m, diff = _run_both(pusht, pusht_reset_to, gym_pusht, init, actions)
    moved = np.abs(g[-1, 2:4] - g[0, 2:4]).max()
    turned = abs((g[-1, 4] - g[0, 4] + np.pi) % (2 * np.pi) - np.pi)
    assert moved > 10 or turned > 0.3  # the push really moved the T
    final_pos_err = np.abs(diff[-1, 2:4]).max()
    final_ang_err = np.abs(diff[-1, 4])
    print(f"final block error vs gym-pusht: {final_pos_err:.2f} px, {final_ang_err:.4f} rad")
    assert final_pos_err < 3.0 and final_ang_err < 0.03


def test_wall_pushes_a_block_placed_inside_it_back_into_the_workspace(pusht, pusht_reset_to):
    """Our walls are half-spaces at 7 and 504 px. (gym-pusht's are thin pymunk segments: a T
    whose bar overlaps one by less than half is pushed out through it, off the workspace, as
    happens for this very state; we keep the T inside instead.)"""
    from envs.pusht import keypoints

    env, _, step = pusht
    state = pusht_reset_to(jax.random.PRNGKey(0), jnp.asarray([250, 250, 480, 300, np.pi / 2], jnp.float32))
    assert float(jnp.max(keypoints(env.block_pose(state.data))[:, 0])) > 510  # starts in the wall
    for _ in range(3):
        state = step(state, jnp.asarray([250.0, 250.0]))
    kp = np.asarray(keypoints(env.block_pose(state.data)))
    assert kp[:, 0].max() < 504.5 and kp[:, 0].min() > 7.0


def test_reward_and_success_follow_coverage(pusht, pusht_reset_to):
    env, _, step = pusht
    from envs.pusht import GOAL_POSE

    # Agent far away, T exactly on the goal (reset_to takes gym-pusht's pre-quirk coordinates).
    cog = np.array([0.0, 45.0])
    c, s = np.cos(GOAL_POSE[2]), np.sin(GOAL_POSE[2])
    pre = GOAL_POSE[:2] - cog + np.array([[c, -s], [s, c]]) @ cog
    state = pusht_reset_to(jax.random.PRNGKey(0), jnp.asarray([20, 20, *pre, GOAL_POSE[2]], jnp.float32))
    assert float(state.metrics["coverage"]) > 0.999
    assert float(state.reward) == 1.0 and float(state.metrics["success"]) == 1.0 and float(state.done) == 1.0
    far = pusht_reset_to(jax.random.PRNGKey(0), jnp.asarray([20, 20, 100, 400, 0.0], jnp.float32))
    cov = float(far.metrics["coverage"])
    assert float(far.reward) == pytest.approx(min(cov / 0.95, 1.0)) and float(far.done) == 0.0
