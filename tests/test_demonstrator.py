"""Demonstrator variability (aloha_jax.experts.demonstrator): the random clock's contract, and a
transfer-cube expert that hesitates and re-grasps still solving its episodes."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aloha_jax.experts import demonstrator as dm


def test_scripted_clock_is_the_identity():
    clock = np.asarray(dm.LEVELS["scripted"].clock(jax.random.PRNGKey(3), 400, jnp.float32(170.0)))
    np.testing.assert_array_equal(clock, np.arange(401, dtype=np.float32))


@pytest.mark.parametrize("level", ["varied", "human"])
def test_uneven_clock_ends_on_time_pauses_and_is_seeded(level):
    d = dm.LEVELS[level]
    clocks = [np.asarray(d.clock(jax.random.PRNGKey(s), 400, jnp.float32(170.0))) for s in range(8)]
    for c in clocks:
        assert c[0] == 0 and abs(c[-1] - 400) < 1e-2  # the plan still ends by the last step
    steps = np.concatenate([np.diff(c) for c in clocks])
    assert np.mean(np.abs(steps) < 1e-6) > 0.02  # hesitations: the clock stands still
    assert np.std(steps[steps > 1e-6]) > 0.1  # uneven speed
    np.testing.assert_array_equal(clocks[0], np.asarray(d.clock(jax.random.PRNGKey(0), 400, jnp.float32(170.0))))
    assert not np.array_equal(clocks[0], clocks[1])


def test_a_regrasp_turns_back_at_its_time_and_comes_forward_again():
    d = dataclasses.replace(dm.LEVELS["human"], regrasp=1.0, regrasp_steps=30)
    c = np.asarray(d.clock(jax.random.PRNGKey(0), 400, jnp.float32(170.0)))
    back = np.flatnonzero(np.diff(c) < -0.5)
    assert len(back) == 30 and np.all(np.diff(back) == 1)  # one run back, 30 steps at unit speed
    assert 170 <= c[back[0]] < 175  # it turns just after the re-grasp's nominal time
    assert abs(c[-1] - 400) < 1e-2


def test_bad_demonstrator_settings_raise():
    with pytest.raises(ValueError, match="unknown demonstrator 'sloppy'"):
        dm.get("sloppy")
    with pytest.raises(ValueError, match="hesitation must be < 1"):
        dm.Demonstrator(hesitation=1.0)
    with pytest.raises(ValueError, match="segment_speed must be >= 0"):
        dm.Demonstrator(segment_speed=-0.1)


def test_a_hesitating_regrasping_expert_still_solves_transfer_cube(cube):
    """Both of two episodes under the human level with a re-grasp forced: the right gripper
    closes on the cube, opens again, closes again, and the transfer still reaches stage 4."""
    from aloha_jax import experts
    from aloha_jax.data import demos

    env, _, _ = cube
    d = dataclasses.replace(dm.LEVELS["human"], regrasp=1.0)
    expert = experts.TransferCubeExpert(env, demonstrator=d)
    data, counts = demos.collect(env, expert, seed=0, num_episodes=2, batch_size=2, max_steps=400)
    assert counts["successes"] == 2, counts
    for e in range(2):
        grip = data["action"][data["episode_index"] == e, 13]  # the right gripper's command
        closes = np.flatnonzero((grip[1:] < 0.5) & (grip[:-1] >= 0.5))
        assert len(closes) >= 2, "no re-grasp: the right gripper closed once"
        assert np.any(np.diff(data["phase"][data["episode_index"] == e]) < 0)  # back to the grasp phase
