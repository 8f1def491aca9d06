"""ALOHA bimanual model and tasks against ACT's simulated scene (as shipped in gym-aloha 0.1.5).

gym-aloha pins mujoco < 3.9, so the README's test command installs it without its dependencies
(`pip install --no-deps gym-aloha==0.1.5`): only its XML and meshes are read, nothing of it runs.
"""

import importlib.util
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs.aloha import START_ARM_POSE
from envs.aloha.constants import ARM_JOINTS, SIDES

REFERENCE = "pip install --no-deps gym-aloha==0.1.5"


def reference_scene(name: str = "bimanual_viperx_transfer_cube.xml") -> str:
    """The path of a gym-aloha asset, found without importing the package (its dependencies are
    not installed); a clear failure when gym-aloha is absent."""
    spec = importlib.util.find_spec("gym_aloha")
    if spec is None or not spec.submodule_search_locations:
        pytest.fail(f"the reference scene is missing: gym-aloha is not installed ({REFERENCE}; "
                    "the README's test command does it)")
    path = os.path.join(spec.submodule_search_locations[0], "assets", name)
    if not os.path.exists(path):
        pytest.fail(f"gym-aloha is installed but has no {path}: install the reference version ({REFERENCE})")
    return path


@pytest.fixture(scope="module")
def act_scene():
    return mujoco.MjModel.from_xml_path(reference_scene())


def test_gripper_links_match_act_for_random_joint_configurations(act_scene, cube):
    ref, ours = act_scene, cube[0].mj_model
    d_ref, d_ours = mujoco.MjData(ref), mujoco.MjData(ours)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(300):
        for side in SIDES:
            for j in ARM_JOINTS:
                jr, jo = ref.joint(f"vx300s_{side}/{j}"), ours.joint(f"{side}/{j}")
                q = rng.uniform(*jr.range)
                d_ref.qpos[jr.qposadr[0]] = q
                d_ours.qpos[jo.qposadr[0]] = q
        mujoco.mj_kinematics(ref, d_ref)
        mujoco.mj_kinematics(ours, d_ours)
        for side in SIDES:
            a = d_ours.site_xpos[ours.site(f"{side}/gripper").id]
            b = d_ref.xpos[ref.body(f"vx300s_{side}/gripper_link").id]
            worst = max(worst, float(np.linalg.norm(a - b)))
    assert worst < 0.005, f"gripper link off by {worst * 1000:.2f} mm"


def test_joint_limits_and_servo_gains_match_act(act_scene, cube):
    ref, ours = act_scene, cube[0].mj_model
    for side in SIDES:
        for j in ARM_JOINTS + ("left_finger", "right_finger"):
            np.testing.assert_allclose(ours.joint(f"{side}/{j}").range, ref.joint(f"vx300s_{side}/{j}").range)
    ref_act = {ref.actuator(i).trnid[0]: i for i in range(ref.nu)}
    for i in range(ours.nu):
        joint = ours.joint(ours.actuator(i).trnid[0]).name
        k = ref_act[ref.joint("vx300s_" + joint).id]
        np.testing.assert_allclose(ours.actuator_gainprm[i, 0], ref.actuator_gainprm[k, 0])
        np.testing.assert_allclose(ours.actuator_ctrlrange[i], ref.actuator_ctrlrange[k])
        if ref.actuator_forcelimited[k]:
            np.testing.assert_allclose(ours.actuator_forcerange[i], ref.actuator_forcerange[k])


def test_reset_starts_at_act_start_pose_with_cube_in_range(cube):
    env, reset, _ = cube
    # The session's jitted reset, called per key: a vmapped copy would cost a compile of its own.
    states = jax.tree.map(lambda *x: jnp.stack(x), *[reset(k) for k in jax.random.split(jax.random.PRNGKey(0), 64)])
    qpos = np.asarray(states.obs[:, :14]).reshape(64, 2, 7)
    np.testing.assert_allclose(qpos[:, :, :6], np.broadcast_to(START_ARM_POSE.reshape(2, 8)[:, :6], (64, 2, 6)), atol=1e-6)
    np.testing.assert_allclose(qpos[:, :, 6], (0.02239 - 0.01844) / (0.058 - 0.01844), atol=1e-5)
    box = np.asarray(states.obs[:, 28:31])
    assert np.all((box[:, 0] >= 0) & (box[:, 0] <= 0.2) & (box[:, 1] >= 0.4) & (box[:, 1] <= 0.6))
    assert box[:, 0].std() > 0.03 and np.all(box[:, 2] == np.float32(0.05))
    assert env.observation_size == 35 and env.action_size == 14 and abs(env.dt - 0.02) < 1e-9
    # obs_type qpos_object: the same observation less the 14 velocities (evaluated eagerly on one
    # reset's data, so no second compile)
    import envs

    one = jax.tree.map(lambda x: x[0], states)
    lean = np.asarray(envs.load("aloha_transfer_cube", obs_type="qpos_object")._obs(one.data))
    full = np.asarray(one.obs)
    np.testing.assert_allclose(lean, np.concatenate([full[:14], full[28:]]), atol=1e-6)


def test_cube_falls_to_the_table_and_rests(cube):
    env, reset, step = cube
    state = reset(jax.random.PRNGKey(1))
    hold = jnp.asarray(np.insert(START_ARM_POSE.reshape(2, 8)[:, :6], 6, 1.0, axis=1).reshape(-1))
    for _ in range(25):
        state = step(state, hold)
    z = float(state.obs[30])
    assert abs(z - 0.02) < 2e-3, f"cube rests at z = {z}"
    assert float(state.metrics["stage"]) == 0 and float(state.metrics["nan"]) == 0


def _pad_centre(model, data, name):
    return data.geom_xpos[model.geom(name).id].copy()


def test_reward_stages_on_hand_built_states(cube):
    """Put the cube into a finger pad (in the air, or also into the table) and read the stage."""
    env, reset, _ = cube
    m = env.mj_model
    d = mujoco.MjData(m)
    stage = jax.jit(lambda q: env.stage(mjx.forward(env.mjx_model, mjx.make_data(env.mjx_model).replace(qpos=q))))
    box = m.joint("red_box_joint").qposadr[0]

    def with_cube_at(qpos, xyz):
        q = qpos.copy()
        q[box:box + 7] = [*xyz, 1, 0, 0, 0]
        return int(stage(jnp.asarray(q, jnp.float32)))

    d.qpos[:] = 0
    for i, adr in enumerate([m.joint(f"{s}/{j}").qposadr[0] for s in SIDES
                             for j in ARM_JOINTS + ("left_finger", "right_finger")]):
        d.qpos[adr] = START_ARM_POSE[i]
    mujoco.mj_kinematics(m, d)
    start = d.qpos.copy()
    right_pad = _pad_centre(m, d, "right/right_pad")
    left_pad = _pad_centre(m, d, "left/left_pad")
    assert right_pad[2] > 0.1 and left_pad[2] > 0.1  # both grippers are up in the air here

    assert with_cube_at(start, [0.1, 0.5, 0.0199]) == 0  # on the table, untouched
    assert with_cube_at(start, [0.1, 0.5, 0.1]) == 0  # in the air, untouched
    assert with_cube_at(start, right_pad) == 2  # right gripper holds it up
    assert with_cube_at(start, left_pad) == 4  # left gripper holds it up: success

    # A configuration whose right (then left) pad reaches down to the table: the cube in both.
    rng = np.random.default_rng(0)
    found = {}
    for _ in range(20000):
        q = start.copy()
        for side in SIDES:
            for j in ARM_JOINTS:
                jj = m.joint(f"{side}/{j}")
                q[jj.qposadr[0]] = rng.uniform(*jj.range)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for side, pad in (("right", "right/right_pad"), ("left", "left/left_pad")):
            c = _pad_centre(m, d, pad)
            if side not in found and 0.005 < c[2] < 0.015:
                found[side] = (q.copy(), c)
        if len(found) == 2:
            break
    assert len(found) == 2
    q, c = found["right"]
    assert with_cube_at(q, c) in (1, 3)  # right pad + table (3 if the left pad is there too)
    q, c = found["left"]
    assert with_cube_at(q, c) == 3  # left pad + table: attempted transfer


def test_aloha_bad_input_errors(cube):
    import envs

    env, reset, _ = cube
    with pytest.raises(ValueError, match=r"action must have shape \(14,\)"):
        env.step(reset(jax.random.PRNGKey(0)), jnp.zeros(7))
    with pytest.raises(ValueError, match=r"expects object qpos of shape \(7,\), got \(3,\)"):
        env.reset_to(jax.random.PRNGKey(0), jnp.zeros(3))
    with pytest.raises(ValueError, match=r"unknown obs_type 'depth'.*\['state', 'qpos_object', 'pixels', 'pixels_agent_pos'\]"):
        envs.load("aloha_transfer_cube", obs_type="depth")


def test_transfer_cube_expert_succeeds_and_labels_phases(cube):
    """Two full 400-step episodes collected as generate_demos does (the script itself is tested
    on Push-T), replayed in joint space: both reach stage 4, with phases in order."""
    from aloha_jax import experts
    from aloha_jax.data import demos
    from aloha_jax.experts import TransferCubeExpert

    env, _, _ = cube
    expert = experts.make("aloha_transfer_cube", env)
    assert isinstance(expert, TransferCubeExpert)
    data, counts = demos.collect(env, expert, seed=0, num_episodes=2, batch_size=2, max_steps=400)
    # Measured on 1000 resets in benchmarks/RESULTS.md; both of two is the floor here.
    assert counts["episodes"] == 2 and counts["successes"] == 2, counts
    assert data["action"].shape == (800, 14) and data["obs"].shape == (800, 35)
    assert np.all(data["episode_length"] == 400)
    for e in range(2):
        phase = data["phase"][data["episode_index"] == e]
        assert np.all(np.diff(phase) >= 0) and set(phase) == set(range(len(TransferCubeExpert.PHASES)))
        reward = data["reward"][data["episode_index"] == e]
        assert reward.max() == 4


def test_contacts_read_mjx_private_layout_or_fail_loudly(cube):
    """envs.base.contacts is the one reader of mujoco-mjx's private `data._impl.contact`: it gives
    every contact slot's geoms and distance, and a Data without that layout fails with the reason."""
    from envs.base import contacts

    env, reset, _ = cube
    data = reset(jax.random.PRNGKey(0)).data
    g1, g2, dist = contacts(data)
    assert g1.shape == g2.shape == dist.shape and g1.shape[0] > 0
    table = env.mj_model.geom("table").id
    assert table in set(np.asarray(g1).tolist()) | set(np.asarray(g2).tolist())  # the pairs' layout, not noise
    with pytest.raises(RuntimeError, match="does not keep contacts in data._impl.contact"):
        contacts(data.replace(_impl=None))
