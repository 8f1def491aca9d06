"""Demonstrator variability (aloha_jax.experts.demonstrator): the random clock's contract, a
transfer-cube expert that hesitates and re-grasps still solving its episodes, and the Push-T
levels: scripted unchanged, each level's statistics moving as its settings say."""

import dataclasses
import functools
import os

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


# ---- Push-T ------------------------------------------------------------------------------------

PUSHT_FIXTURE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "pusht_scripted_seed11.npz")


@functools.lru_cache(maxsize=None)
def _pusht_demos(level: str, episodes: int = 32):
    """(arrays, counts) of `episodes` Push-T demos at `level` (seed 11), collected once per level."""
    import envs
    from aloha_jax import experts
    from aloha_jax.data import demos

    env = envs.load("pusht")
    return demos.collect(env, experts.make("pusht", env, level), seed=11, num_episodes=episodes,
                         batch_size=episodes, max_steps=300)


def test_pusht_scripted_level_is_the_greedy_expert_step_for_step():
    """Seed 11's first 4 episodes against the actions the expert took before it had levels
    (recorded at commit 93dc4ed with PushTExpert(env), 4 episodes in one batch, jax 0.10.2 on the
    CPU); episode seeds do not depend on how many episodes a run draws."""
    arrays, _ = _pusht_demos("scripted")
    first = arrays["episode_index"] < 4
    with np.load(PUSHT_FIXTURE, allow_pickle=False) as f:
        np.testing.assert_array_equal(arrays["episode_length"][:4], f["episode_length"])
        np.testing.assert_array_equal(arrays["episode_strategy"][:4], f["episode_strategy"])
        np.testing.assert_allclose(arrays["action"][first], f["action"], atol=1e-3)
    assert dm.PUSHT_LEVELS["scripted"].scripted and not dm.PUSHT_LEVELS["human"].scripted


def test_pusht_levels_move_their_statistics_and_keep_only_successes():
    """scripted -> varied -> human: more pauses (pace, hesitations), more going round both sides
    in one episode (switch), longer episodes; the greedy expert pauses almost never; every kept
    demo ends in success, and the levels still solve most episodes."""
    from aloha_jax.data import demo_stats

    stats = {}
    for level in ("scripted", "varied", "human"):
        arrays, counts = _pusht_demos(level)
        assert counts["successes"] >= 0.5 * counts["episodes"], (level, counts)
        ends = arrays["episode_ends"] - 1
        assert np.all(arrays["success"][ends] > 0) and np.all(arrays["reward"][ends] >= 0.999)
        stats[level] = demo_stats.pusht(arrays)
    s, v, h = (stats[k] for k in ("scripted", "varied", "human"))
    assert s["pause_fraction"] < 0.01 < v["pause_fraction"] < h["pause_fraction"]
    assert s["orbit_direction_entropy_bits"] < v["orbit_direction_entropy_bits"] < h["orbit_direction_entropy_bits"]
    assert s["length_mean"] < v["length_mean"] < h["length_mean"]


def test_pusht_hesitation_alone_pauses_the_hand_as_often_as_it_says():
    """A demonstrator whose only departure is hesitating 30% of its 10-step segments stands
    still about 30% of the time (the greedy expert: almost never, the levels test)."""
    import envs
    from aloha_jax import experts
    from aloha_jax.data import demo_stats, demos

    env = envs.load("pusht")
    d = dm.PushTDemonstrator(pace=dm.Demonstrator(hesitation=0.3, segment_steps=10))
    arrays, counts = demos.collect(env, experts.PushTExpert(env, d), seed=5, num_episodes=24, batch_size=24,
                                   max_steps=300)
    assert counts["successes"] >= 12, counts
    assert 0.2 < demo_stats.pusht(arrays)["pause_fraction"] < 0.4


@functools.lru_cache(maxsize=None)
def _planned():
    """A Push-T start, its expert state and the planner's scores: (env, es, pose, agent, plan)."""
    import envs
    from aloha_jax import experts

    env = envs.load("pusht")
    state = jax.jit(env.reset)(jax.random.PRNGKey(2))
    expert = experts.PushTExpert(env)
    es = expert.init(jax.random.PRNGKey(0))
    pose, agent = env.block_pose(state.data), env.agent_pos(state.data)
    return env, es, pose, agent, jax.jit(expert._plan)(pose, agent, es.target, es.banned)


def _choose(demo, es, engaged=None, step=0):
    """One call of the demonstrator's contact choice on the planned start."""
    from aloha_jax import experts
    from aloha_jax.experts import pusht

    env, _, pose, _, (rate, flat, _, _, _, _, engaged0) = _planned()
    i, j = flat // len(pusht.PUSH_LENGTHS), flat % len(pusht.PUSH_LENGTHS)
    expert = experts.PushTExpert(env, demo)
    return expert._choose(es, rate, i, jnp.asarray(pusht.PUSH_LENGTHS)[j], engaged0 if engaged is None else engaged,
                          pose, jax.random.PRNGKey(step)), int(i), rate


def test_pusht_switch_flips_the_way_round_at_a_new_contact_choice_only():
    _, es, *_ = _planned()
    (_, _, new), best, _ = _choose(dm.PushTDemonstrator(switch=1.0), es)
    assert float(new.preferred) == -float(es.preferred) and float(new.direction) == float(new.preferred)
    (_, _, same), _, _ = _choose(dm.PushTDemonstrator(switch=1.0), es.replace(target=jnp.int32(best)))
    assert float(same.preferred) == float(es.preferred)  # the planner kept its contact: no choice made


def test_pusht_detour_holds_another_contact_for_its_contact_steps_then_lets_the_planner_correct():
    from aloha_jax.experts import pusht

    _, es, *_ = _planned()
    d = dm.PushTDemonstrator(detour=1.0, hold_steps=3, detour_timeout=5)
    (i, length, held), best, rate = _choose(d, es)
    per_contact = np.where(np.arange(len(pusht.CAND_POINTS)) == best, -np.inf, np.max(np.asarray(rate), -1))
    assert int(i) != best and int(i) in np.argsort(-per_contact)[:d.detour_top] and np.isfinite(per_contact[int(i)])
    assert float(length) == pusht.PUSH_LENGTHS[int(np.argmax(np.asarray(rate)[int(i)]))]
    touching = jnp.zeros(len(pusht.CAND_POINTS), bool).at[int(i)].set(True)
    for k in range(3):  # three steps of contact with the held contact, then the planner's again
        assert int(held.forced) == int(i)
        (i2, _, held), _, _ = _choose(d, held.replace(target=i), touching, step=k + 1)
        assert int(i2) == int(i)
    assert int(held.forced) == -1
    (_, _, away), _, _ = _choose(d, es)
    for k in range(6):  # never reached: given up after detour_timeout steps out of contact
        assert int(away.forced) == int(i)
        (_, _, away), _, _ = _choose(d, away.replace(target=i), jnp.zeros_like(touching), step=k + 1)
    assert int(away.forced) == -1


def test_pusht_overshoot_lengthens_a_push_begun_near_the_goal_only():
    from aloha_jax.experts import pusht

    env, es, pose, agent, plan = _planned()
    (_, base_length, _), best, _ = _choose(dm.PushTDemonstrator(), es)
    touching = jnp.zeros(len(pusht.CAND_POINTS), bool).at[best].set(True)  # a push begins
    es = es.replace(target=jnp.int32(best))
    (_, near, held), _, _ = _choose(dm.PushTDemonstrator(overshoot=1.0, near_goal=1e9), es, touching)
    assert float(near) == pytest.approx(2.5 * float(base_length)) and int(held.forced) == best
    (_, far, _), _, _ = _choose(dm.PushTDemonstrator(overshoot=1.0, near_goal=0.0), es, touching)
    assert float(far) == float(base_length)


def test_pusht_backoff_retreats_along_the_last_face_for_its_steps():
    from aloha_jax import experts

    env, es, pose, agent, plan = _planned()
    expert = experts.PushTExpert(env, dm.PushTDemonstrator(backoff=1.0, backoff_steps=2, backoff_px=5.0))
    normal = jnp.array([0.0, 1.0])
    es = es.replace(engaged=jnp.asarray(True), last_normal=normal)
    goal = agent + jnp.array([40.0, 0.0])
    for _ in range(2):  # the push has ended: two steps aiming 10 px behind the hand, against the normal
        target, es = expert._hand(es, goal, agent, jnp.asarray(False), normal, jax.random.PRNGKey(0))
        np.testing.assert_allclose(np.asarray(target), np.asarray(agent - 10.0 * normal), atol=1e-5)
    target, es = expert._hand(es, goal, agent, jnp.asarray(False), normal, jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(target), np.asarray(goal), atol=1e-5)


def test_bad_pusht_demonstrator_settings_raise():
    import envs
    from aloha_jax import experts

    with pytest.raises(ValueError, match=r"unknown Push-T demonstrator 'sloppy'; valid: \['human', 'scripted'"):
        experts.make("pusht", envs.load("pusht"), "sloppy")
    with pytest.raises(ValueError, match="detour must be in \\[0, 1\\], got 1.5"):
        dm.PushTDemonstrator(detour=1.5)
    with pytest.raises(ValueError, match="hold_steps must be >= 1"):
        dm.PushTDemonstrator(hold_steps=0)
    with pytest.raises(ValueError, match="detour_top must be < 36"):
        experts.PushTExpert(envs.load("pusht"), dm.PushTDemonstrator(detour_top=36))
