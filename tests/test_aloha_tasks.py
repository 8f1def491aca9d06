"""ALOHA insertion and transport-and-place: reward stages on hand-built states and the scripted
experts on a small batch (transfer cube and the model itself: tests/test_aloha.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx



def test_insertion_stages_on_hand_built_states(insertion):
    env, reset, _ = insertion
    m = env.mj_model
    stage = jax.jit(lambda q: env.stage(mjx.forward(env.mjx_model, mjx.make_data(env.mjx_model).replace(qpos=q))))
    state = reset(jax.random.PRNGKey(0))
    q0 = np.asarray(state.data.qpos).copy()
    peg, sock = m.joint("red_peg_joint").qposadr[0], m.joint("blue_socket_joint").qposadr[0]

    def at(peg_xyz, socket_xyz):
        q = q0.copy()
        q[peg:peg + 7] = [*peg_xyz, 1, 0, 0, 0]
        q[sock:sock + 7] = [*socket_xyz, 1, 0, 0, 0]
        return int(stage(jnp.asarray(q, jnp.float32)))

    assert at([0.15, 0.5, 0.0099], [-0.15, 0.5, 0.0219]) == 0  # both resting apart on the table
    # Peg 1 cm into the socket's mouth and 9 mm off its axis, so it rubs the side wall.
    assert at([0.0, 0.5, 0.2], [-0.1095, 0.5, 0.2]) == 0  # centred: it touches no wall yet
    assert at([0.0, 0.509, 0.2], [-0.1095, 0.5, 0.2]) == 3  # in the air
    assert at([0.0, 0.509, 0.0119], [-0.1095, 0.5, 0.0219]) == 0  # the same on the table
    assert at([-0.07, 0.5, 0.2], [-0.12, 0.5, 0.2]) == 4  # peg reaches the pin


def _act(expert):
    """The expert's step as one jitted call: (action, new expert state, its phase), the phase as
    generate_demos records it."""
    def act(es, state):
        action, es = expert.act(es, state)
        return action, es, expert.phase(es)
    return jax.jit(act)


def test_insertion_expert_solves_two_episodes(insertion):
    from aloha_jax.utils.seeds import episode_seeds
    from aloha_jax.experts import InsertionExpert
    from conftest import expert_episodes

    env, reset, step = insertion
    expert = InsertionExpert(env)
    episodes = expert_episodes(reset, step, _act(expert), jax.jit(expert.init), episode_seeds(0, 2), 400)
    # 200/200 on 200 resets (benchmarks/RESULTS.md); both of two is the floor here.
    assert all(e["success"] for e in episodes)
    for e in episodes:  # every phase, in order
        assert np.all(np.diff(e["phase"]) >= 0) and set(e["phase"]) == set(range(len(expert.PHASES)))


def test_finger_pads_press_on_the_table(insertion):
    """At the insertion expert's former 4 mm grasp height the pitched pads aim below the table
    top; the pad-table contact stops them as gym-aloha's table does (without it they sink 11 mm)."""
    from aloha_jax.experts import InsertionExpert

    env, reset, step = insertion
    expert = InsertionExpert(env)
    expert.grasp_height = 0.004
    act = _act(expert)
    m = env.mj_model
    pads = np.array([m.geom(f"{s}/{p}").id for s in ("left", "right") for p in ("left_pad", "right_pad")])
    k_env, k_exp = jax.random.split(jax.random.PRNGKey(0))
    state, es = reset(k_env), jax.jit(expert.init)(k_exp)
    lowest = np.inf
    for _ in range(230):  # through the grasp
        action, es, _ = act(es, state)
        state = step(state, action)
        rot, centre = np.asarray(state.data.geom_xmat)[pads].reshape(-1, 3, 3), np.asarray(state.data.geom_xpos)[pads]
        lowest = min(lowest, float(np.min(centre[:, 2] - np.einsum("gj,gj->g", np.abs(rot[:, 2]), m.geom_size[pads]))))
    assert -0.003 < lowest < 0.0  # they reach the table and stay on it


def test_transport_place_stages_and_goal_observation(transport):
    env, reset, _ = transport
    reset_to = jax.jit(env.reset_to)
    goal = [0.02, 0.34]

    def at(bar_xyz, yaw=0.0):  # the stage of the state reset_to builds (arms at the start pose)
        q = [*bar_xyz, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2), *goal]
        state = reset_to(jax.random.PRNGKey(0), jnp.asarray(q, jnp.float32))
        return int(state.metrics["stage"]), state

    s, state = at([0.02, 0.34, 0.0149])
    assert s == 4  # at rest on the table, wholly inside, no gripper: placed
    np.testing.assert_allclose(np.asarray(state.obs[-2:]), goal, atol=1e-6)  # the policy sees the goal
    assert env.observation_size == 37
    assert at([0.02, 0.50, 0.0149])[0] == 0  # outside the region
    assert at([0.09, 0.34, 0.0149])[0] == 0  # sticks out of the region's end (0.19 > 0.17)
    assert at([0.02, 0.34, 0.0149], yaw=0.6)[0] == 0  # turned: corners leave the 8 cm strip
    assert at([0.02, 0.34, 0.2])[0] == 0  # above the region but nobody holds it
    with pytest.raises(ValueError, match=r"expects object qpos of shape \(9,\)"):
        env.reset_to(jax.random.PRNGKey(0), jnp.zeros(7))


def test_transport_place_expert_solves_two_episodes(transport):
    from aloha_jax.utils.seeds import episode_seeds
    from aloha_jax.experts import TransportPlaceExpert
    from conftest import expert_episodes

    env, reset, step = transport
    expert = TransportPlaceExpert(env)
    seeds = episode_seeds(0, 2)
    episodes = expert_episodes(reset, step, _act(expert), jax.jit(expert.init), seeds, 400)
    assert all(e["success"] for e in episodes)
    for e in episodes:  # the bar carried at least 25 cm from where it started
        start = np.asarray(e["state"].info["init_state"][:2])
        end = np.asarray(env.object_state(e["state"].data)[:2])
        assert np.linalg.norm(end - start) > 0.25, (start, end)
    # The wrist stays on the branch near the start pose (forearm roll and wrist rotate near 0),
    # not the equivalent one at their +-3.14 joint limits (ik_posture_weight).
    roll_rotate = np.stack([e["action"] for e in episodes])[..., [3, 5, 10, 12]]
    assert np.abs(roll_rotate).max() < 1.5, np.abs(roll_rotate).max()


def test_transport_place_bar_yaw_turns_the_bar_and_nothing_else():
    import envs

    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    straight = jax.vmap(envs.load("aloha_transport_place").sample_object_qpos)(keys)
    turned = jax.vmap(envs.load("aloha_transport_place", bar_yaw_deg=10.0).sample_object_qpos)(keys)
    np.testing.assert_array_equal(np.asarray(straight[:, 3:7]), np.tile([1.0, 0, 0, 0], (64, 1)))
    np.testing.assert_array_equal(np.asarray(turned[:, [0, 1, 2, 7, 8]]), np.asarray(straight[:, [0, 1, 2, 7, 8]]))
    q = np.asarray(turned[:, 3:7])
    yaw = np.degrees(2 * np.arctan2(q[:, 3], q[:, 0]))
    assert np.all(np.abs(yaw) <= 10.0) and yaw.min() < -5 and yaw.max() > 5
    np.testing.assert_allclose(q[:, 1:3], 0.0)


def test_transport_place_goal_half_is_the_placement_tolerance(transport):
    """A bar set down 2 cm off the goal's centre line is inside the default region (its edge 3.5
    cm off, the region's 4 cm) but not inside one of half width 2.5 cm; the drawn region is the
    tolerance. (One reset serves both: the region's size changes the model's geometry and the
    check, not the state.)"""
    import envs

    default, reset, _ = transport
    tight = envs.load("aloha_transport_place", goal_half=(0.12, 0.025))
    np.testing.assert_allclose(tight.mj_model.geom("goal_region").size[:2], [0.12, 0.025])
    np.testing.assert_allclose(default.mj_model.geom("goal_region").size[:2], [0.15, 0.04])
    state = reset(jax.random.PRNGKey(0))
    goal = np.asarray(default.goal_xy(state.data))
    i = default._object_qpos
    inside = {}
    for name, env in (("default", default), ("tight", tight)):
        for dy in (0.0, 0.02):
            qpos = state.data.qpos.at[i[:2]].set(jnp.asarray(goal + [0.0, dy])).at[i[2]].set(0.015)
            inside[name, dy] = bool(env.footprint_inside(state.data.replace(qpos=qpos)))
    assert inside == {("default", 0.0): True, ("default", 0.02): True, ("tight", 0.0): True, ("tight", 0.02): False}
    with pytest.raises(ValueError, match="goal_half .*larger than the bar's own"):
        envs.load("aloha_transport_place", goal_half=(0.09, 0.03))


def test_flip_handover_counts_only_a_flipped_cuboid_set_down_in_the_region():
    """Stage 4 needs the marker facing -y: the cuboid resting at the goal unturned is stage 0,
    turned half a turn about its long axis stage 4; outside the region it is not placed."""
    import envs

    env = envs.load("aloha_flip_handover")
    reset_to = jax.jit(env.reset_to)
    key = jax.random.PRNGKey(0)
    stage = lambda xy, quat: int(reset_to(key, jnp.array([*xy, 0.0148, *quat])).metrics["stage"])
    assert stage((0.0, 0.5), (1.0, 0.0, 0.0, 0.0)) == 0
    assert stage((0.0, 0.5), (0.0, 1.0, 0.0, 0.0)) == 4
    assert stage((0.0, 0.6), (0.0, 1.0, 0.0, 0.0)) == 0
    with pytest.raises(ValueError, match="face_tol_deg 95.0: expected an angle in"):
        envs.load("aloha_flip_handover", face_tol_deg=95.0)


def test_flip_handover_expert_turns_and_places_the_cuboid():
    """The scripted expert solves at least 9 of 10 episodes (39 of 40 measured), each ending with
    the marker facing -y and the cuboid in the goal region at the table's centre."""
    import envs
    from aloha_jax import experts
    from aloha_jax.utils.seeds import episode_seeds

    env = envs.load("aloha_flip_handover", obs_type="qpos_object")
    expert = experts.make("aloha_flip_handover", env)

    def episode(seed):
        k_env, k_exp = jax.random.split(jax.random.PRNGKey(seed))
        state, es = env.reset(k_env), expert.init(k_exp)

        def step(carry, _):
            state, es, solved = carry
            action, es = expert.act(es, state)
            state = env.step(state, action)
            return (state, es, solved | (state.metrics["success"] > 0)), None

        (state, _, solved), _ = jax.lax.scan(step, (state, es, False), None, length=600)
        return solved & (state.metrics["nan"] == 0), env.marker_normal(state.data), env.object_state(state.data)[:2]

    seeds = jnp.asarray(episode_seeds(0, 10))
    solved, normal, xy = (np.asarray(x) for x in jax.jit(jax.vmap(episode))(seeds))
    assert solved.sum() >= 9, solved
    assert np.all(normal[solved, 1] < -0.94), normal[solved]  # within 20 degrees of -y
    assert np.all(np.abs(xy[solved] - [0.0, 0.5]) < 0.03), xy[solved]


def test_transport_place_disturbances_move_the_goal_once_and_kick_the_bar_once(transport):
    """`goal_move` moves the region (and the observed goal) once, the step after the bar is first
    lifted, by d in [goal_move / 2, goal_move] along x; `nudge_speed` kicks the bar once, its
    drawn delay after it first comes above the goal; before either strikes, and in the default
    task, the steps are the undisturbed ones."""
    import envs

    env, reset, step = transport
    moved = envs.load("aloha_transport_place", goal_move=0.06, nudge_speed=0.3)
    m_reset, m_step = jax.jit(moved.reset), jax.jit(moved.step)
    action = env.robot_qpos(reset(jax.random.PRNGKey(1)).data)  # hold the start pose
    base, dist = reset(jax.random.PRNGKey(1)), m_reset(jax.random.PRNGKey(1))
    assert set(base.info) < set(dist.info) and not {"goal_offset", "nudge_vel"} & set(base.info)
    delay = int(dist.info["nudge_delay"])
    goal0 = np.asarray(moved.goal_xy(dist.data))
    for t in range(12):
        stage = 2.0 if t < 2 else 3.0  # the episode so far: lifted from step 1, above the goal from step 2
        if t >= 1:
            base = base.replace(info=dict(base.info, max_stage=jnp.float32(stage)))
            dist = dist.replace(info=dict(dist.info, max_stage=jnp.float32(stage)))
        before = np.asarray(dist.data.qvel[moved._object_dofs()[:2]])
        base, dist = step(base, action), m_step(dist, action)
        goal = np.asarray(moved.goal_xy(dist.data))
        if t == 0:  # nothing lifted yet: the undisturbed step
            np.testing.assert_array_equal(np.asarray(dist.data.qpos), np.asarray(base.data.qpos))
            np.testing.assert_array_equal(goal, goal0)
        else:
            shift = goal - goal0
            assert 0.03 <= abs(shift[0]) <= 0.06 and shift[1] == 0.0, shift
            np.testing.assert_allclose(np.asarray(dist.obs[-2:]), goal, atol=1e-6)
            np.testing.assert_array_equal(np.asarray(moved.goal_xy(base.data)), goal0)
        if t == 1:
            first = goal
        if t > 1:
            np.testing.assert_array_equal(goal, first)  # it moves once
        kicked = np.linalg.norm(np.asarray(dist.data.qvel[moved._object_dofs()[:2]]) - before)
        if t == 2 + delay:
            kick_seen = kicked
    assert kick_seen > 0.1, kick_seen  # the step that kicks changes the bar's speed
    assert not np.array_equal(np.asarray(dist.data.qpos[moved._object_qpos[:2]]),
                              np.asarray(base.data.qpos[env._object_qpos[:2]]))
    for bad in ({"goal_move": -0.01}, {"goal_move": 0.2}, {"nudge_speed": 5.0}):
        with pytest.raises(ValueError, match="transport_place (goal_move|nudge_speed)"):
            envs.load("aloha_transport_place", **bad)
