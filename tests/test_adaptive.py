"""Adaptive action chunking: the label heuristic, the chunk-size head's learning, and the gate."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aloha_jax import decoding, policies, train
from aloha_jax.data import chunk_labels, dataset, normalize
from conftest import fake_policy

SIZES = (5, 10, 15, 20, 25, 30)


def test_labels_shrink_before_contact_and_stay_short_through_it():
    # One 60-step episode: free motion, a grasp (steps 40-44), then free motion again.
    precise = np.zeros(60, bool)
    precise[40:45] = True
    labels = np.asarray(SIZES)[chunk_labels.labels_from_mask(precise, np.array([60]), SIZES)]
    assert labels[0] == 30  # 40 free steps ahead: the longest chunk fits
    assert labels[10] == 30 and labels[11] == 25  # at t = 11 only 29 steps remain before the grasp
    assert labels[25] == 15 and labels[36] == 5  # shrinking as the contact approaches
    assert np.all(labels[40:45] == 5)  # short through the contact
    assert labels[45] == 30  # the episode's end is not a precise event
    # Each episode has its own distances: a contact in the second does not shorten the first.
    mask = np.zeros(40, bool)
    mask[22] = True
    two = np.asarray(SIZES)[chunk_labels.labels_from_mask(mask, np.array([20, 40]), SIZES)]
    assert two[19] == 30 and two[20] == 5 and two[22] == 5 and two[23] == 30


def test_precise_signals_phases_gripper_and_reward():
    n = 50
    action = np.zeros((n, 14), np.float32)
    action[:, 6] = 1.0
    action[30:, 6] = 0.0  # the left gripper closes between steps 29 and 30
    phase = np.zeros(n, np.int32)
    phase[10:12] = 1  # 'grasp'
    cfg = chunk_labels.default_config("aloha_transfer_cube")
    mask = chunk_labels.precise_mask(action, np.array([n]), cfg, phase, ("approach", "grasp"))
    want = np.zeros(n, bool)
    want[10:12] = True
    want[29 - cfg.gripper_window:30 + cfg.gripper_window + 1] = True
    np.testing.assert_array_equal(mask, want)
    pusht = chunk_labels.default_config("pusht")
    reward = np.linspace(0, 1, n)
    m = chunk_labels.precise_mask(np.zeros((n, 2)), np.array([n]), pusht, reward=reward)
    np.testing.assert_array_equal(m, reward >= 0.8)
    bad = chunk_labels.default_config()
    bad.sizes = (10, 5)
    with pytest.raises(ValueError, match="increasing"):
        chunk_labels.compute({"action": action, "episode_ends": np.array([n])}, bad)


def _labelled_data(policy_name, **over):
    """A tiny dataset whose chunk label is a function of the observation (learnable)."""
    rng = np.random.default_rng(0)
    n = 64
    obs = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    action = np.stack([np.sin(3 * obs[:, 0]), obs[:, 1] * obs[:, 2]], -1).astype(np.float32)
    label = (obs[:, 0] > 0).astype(np.int32) * 3 + (obs[:, 1] > 0).astype(np.int32)
    cfg = policies.default_config(policy_name)
    cfg.update(over)
    norm = normalize.fit(obs, action, cfg.norm_mode)
    policy = policies.make(cfg, norm, 2)
    data = dataset.from_arrays(obs, action, np.array([32, 64]), policy.obs_horizon, policy.horizon,
                               chunk_label=label)
    return policy, data


TINY = {
    "adaptive": dict(horizon=10, action_horizon=10, chunk_sizes=(2, 4, 6, 8, 9, 10), embed_dim=64,
                     state_hidden=(64,), action_head=(64,), chunk_head=(64,)),
    "act": dict(d_model=32, heads=2, ff_dim=64, enc_layers=1, dec_layers=1, cvae_layers=1, latent_dim=4,
                horizon=10, action_horizon=10, dropout=0.0, chunk_sizes=(2, 4, 6, 8, 9, 10), chunk_head=(64,)),
    # the head on the (multimodal) Diffusion Policy; its chunk is horizon - (obs_horizon - 1) = 11
    "diffusion": dict(obs_horizon=2, horizon=12, action_horizon=8, down_dims=(16, 32), step_embed_dim=16,
                      sampler="ddim", num_inference_steps=2, chunk_sizes=(2, 4, 6, 8, 9, 10), chunk_head=(64,)),
}


@pytest.mark.parametrize("name", ["adaptive", "act", "diffusion"])
def test_chunk_head_learns_the_labels(name):
    policy, data = _labelled_data(name, **TINY[name])
    tc = train.default_config()
    tc.update(dict(num_steps=300, steps_per_call=100, log_every=100, ckpt_every=100, batch_size=32, lr=3e-3,
                   warmup_steps=20, ema_decay=0.0, weight_decay=0.0))
    trainer = train.Trainer(tc, policy, data)
    everything = data.gather(jnp.arange(data.num_windows))
    probe = jax.jit(lambda p: policy.loss(p, everything, jax.random.PRNGKey(3), train=False)[1])
    state = trainer.init_state()
    first = probe(state.params)
    for _ in range(3):
        state, _ = trainer.update(state)
    last = probe(state.params)
    assert float(last["ce"]) < float(first["ce"]) / 4, (first["ce"], last["ce"])
    assert float(last["chunk_acc"]) > 0.9
    # The gate's K_t is the head's argmax, in chunk-size units.
    hist = jax.tree.map(lambda x: x[0], everything["obs"])
    chunk, k = jax.jit(lambda p, h: policy.sample_chunk(p, h, jax.random.PRNGKey(0), 1, return_chunk_size=True))(
        state.params, hist)
    assert chunk.shape == (1, policy.chunk_size, 2)
    assert int(k) == TINY[name]["chunk_sizes"][int(everything["chunk_label"][0])]


def test_gate_executes_exactly_k_actions_before_replanning():
    # The "policy" returns chunk t (values 100 t + i) and a K that cycles 3, 1, 4.
    ks = [3, 1, 4, 3, 1, 4]
    chunks = np.array([[[100 * t + i] for i in range(5)] for t in range(6)], np.float32)
    calls = []

    def at(t):
        def sample(rng, n, return_chunk_size=False):
            assert return_chunk_size
            return jnp.asarray(chunks[len(calls)])[None].repeat(n, 0), jnp.asarray(ks[len(calls)])
        return sample

    dec = decoding.make("adaptive", fake_policy(sizes=(1, 3, 4)))
    s = dec.init(1, 5)
    out = []
    for t in range(8):
        if bool(dec.needs_plan(s, jnp.asarray(t))):
            s = dec.plan(s, at(t), jax.random.PRNGKey(t))
            calls.append(t)
        a, s = dec.act(s)
        out.append(int(a[0]))
    assert calls == [0, 3, 4]  # plans after exactly 3, then 1, then 4 actions
    assert out == [0, 1, 2, 100, 200, 201, 202, 203]
    frozen = decoding.make("frozen25", fake_policy())
    assert isinstance(frozen, decoding.OpenLoop) and frozen.action_horizon == 25  # K fixed: 25 open loop
    with pytest.raises(ValueError, match="exceeds"):
        frozen.init(1, 20)
    with pytest.raises(ValueError, match="chunk-size head"):
        decoding.make("adaptive", fake_policy())


class _Staged:
    """A task whose stage is the number of steps taken // 6 (0, 1, 2, ...), for the rollout."""
    action_size, init_state_size = 1, 1

    def _state(self, t):
        from envs.base import State
        return State(data={"t": t}, obs=jnp.stack([t]), reward=t // 6, done=jnp.zeros(()),
                     metrics={"success": jnp.zeros(()), "stage": (t // 6).astype(jnp.float32), "nan": jnp.zeros(())})

    def reset(self, rng):
        return self._state(jnp.zeros((), jnp.int32))

    def step(self, state, action):
        return self._state(state.data["t"] + 1)

    def state_vector(self, data):
        return data["t"][None]


class _ChunkPolicy:
    chunk_size, obs_horizon, past_steps, sizes, stochastic, fixed_noise = 6, 1, 0, (), False, False

    def sample_chunk(self, params, hist, rng, n, **kw):  # chunk planned at step t: 100 t + i
        return jnp.broadcast_to(100.0 * hist[-1, 0] + jnp.arange(6.0)[:, None], (n, 6, 1))


def test_stage_schedule_executes_the_stages_chunk_length_read_at_each_plan():
    from aloha_jax.eval import rollout

    dec = decoding.make("stage_schedule:4-2-1", _ChunkPolicy())
    assert isinstance(dec, decoding.StageSchedule) and dec.lengths == (4, 2, 1)
    assert dec.static_form() == decoding.make("stage_schedule:5-5-5", _ChunkPolicy()).static_form()
    run = rollout.make_rollout(_Staged(), _ChunkPolicy(), dec.static_form(), rollout.RolloutSpec(num_steps=20, record=True))
    out = jax.jit(run)(None, jax.random.split(jax.random.PRNGKey(0), 2), dec_args=dec.traced())
    # plans at 0 and 4 (stage 0: 4 actions), 8 and 10 (stage 1: 2), then every step from 12 (stage 2: 1)
    planned = [0, 0, 0, 0, 4, 4, 4, 4, 8, 8, 10, 10, 12, 13, 14, 15, 16, 17, 18, 19]
    offset = [0, 1, 2, 3] * 2 + [0, 1] * 2 + [0] * 8
    np.testing.assert_array_equal(out["action"][0, :, 0], 100 * np.array(planned) + np.array(offset))
    np.testing.assert_array_equal(out["chunk_size"][0], [4] * 8 + [2] * 4 + [1] * 8)
    # the stages past the schedule's last take its last length; the lengths are checked
    assert decoding.make("stage_schedule:lengths=(3,)", fake_policy()).lengths == (3,)
    for bad, match in [("stage_schedule", "one chunk length"), ("stage_schedule:2-0", "one chunk length"),
                       ("stage_schedule:2-x", "bad value")]:
        with pytest.raises(ValueError, match=match):
            decoding.make(bad, fake_policy())
    with pytest.raises(ValueError, match="exceeds"):
        decoding.make("stage_schedule:7", fake_policy()).init(1, 6)
    with pytest.raises(ValueError, match="stage metric"):
        dec.observe(dec.init(1, 6), {"success": jnp.zeros(())})


def test_robustness_perturbations_move_objects_and_blur_observations():
    import envs
    from aloha_jax.eval import rollout
    from envs.noise import InitPerturbation, ObsNoise

    pert = InitPerturbation(max_shift=0.05, max_yaw_deg=10.0)
    cube = envs.load("aloha_transfer_cube")
    init = cube.sample_object_qpos(jax.random.PRNGKey(0))
    moved = jax.jit(jax.vmap(lambda k: pert.apply(cube, k, init)))(jax.random.split(jax.random.PRNGKey(1), 200))
    shift = np.linalg.norm(np.asarray(moved[:, :2] - init[:2]), axis=1)
    assert shift.max() <= 0.05 + 1e-6 and shift.max() > 0.04
    np.testing.assert_allclose(np.asarray(moved[:, 2]), float(init[2]))  # height unchanged
    # The cube starts upright (identity quaternion): the result is a pure yaw of at most 10 deg.
    q = np.asarray(moved[:, 3:7])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(q[:, 1:3], 0.0, atol=1e-6)
    yaw = np.degrees(2 * np.arctan2(q[:, 3], q[:, 0]))
    assert np.abs(yaw).max() <= 10.0 + 1e-4 and np.abs(yaw).max() > 8.0

    noisy = ObsNoise(std=2.0).apply(jax.random.PRNGKey(0), {"x": jnp.zeros((1000,)), "img": jnp.zeros((4, 4, 3), jnp.uint8)})
    assert float(jnp.std(noisy["x"])) == pytest.approx(2.0, rel=0.1) and int(noisy["img"].sum()) == 0

    # In the fused rollout: a policy that commands its observed agent position (state[:2]).
    env = envs.load("pusht")

    class Echo:
        obs_horizon, chunk_size = 1, 1

        def sample_chunk(self, params, hist, rng, n, **kw):
            return jnp.broadcast_to(hist[-1, :2], (n, 1, 2))

    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    # One rollout built with both models serves every setting: their magnitudes are traced.
    shared = jax.jit(rollout.make_rollout(env, Echo(), decoding.OpenLoop(1), rollout.RolloutSpec(
        num_steps=2, record=True, obs_noise=ObsNoise(), init_perturbation=InitPerturbation())))
    both = {"obs_noise": {"std": 20.0}, "init_perturbation": {"max_shift": 30.0, "max_yaw_deg": 0.0}}
    pert = np.asarray(shared(None, keys, robust=both)["state"])
    # At magnitude 0 it runs the episodes exactly as the rollout built without the models.
    zero = {"obs_noise": {"std": 0.0}, "init_perturbation": {"max_shift": 0.0, "max_yaw_deg": 0.0}}
    plain = jax.jit(rollout.make_rollout(env, Echo(), decoding.OpenLoop(1), rollout.RolloutSpec(num_steps=2, record=True)))
    plain_states = np.asarray(plain(None, keys)["state"])
    np.testing.assert_array_equal(np.asarray(shared(None, keys, robust=zero)["state"]), plain_states)
    with pytest.raises(ValueError, match="built without it"):
        plain(None, keys, robust={"obs_noise": {"std": 1.0}})
    with pytest.raises(ValueError, match="no field"):
        shared(None, keys, robust={"obs_noise": {"sigma": 1.0}})
    # Unperturbed, the block starts where the task's own reset puts it and this policy, holding
    # the agent still, leaves it there: the plain rollout's first state.
    block_shift = np.linalg.norm(pert[:, 0, 2:4] - plain_states[:, 0, 2:4], axis=-1)
    assert np.all(block_shift > 0.1) and np.all(block_shift < 31.0)
    # Without noise this policy holds the agent still; seeing itself displaced, it moves.
    assert np.linalg.norm(np.diff(pert[:, :, :2], axis=1), axis=-1).max() > 1.0


def test_robustness_settings_from_flags():
    from envs.noise import InitPerturbation, ObsNoise
    from aloha_jax.eval import robustness_settings

    got = robustness_settings(["nominal", "pose", "obs"], 0.05, 10.0, 0.002)
    assert got == {"nominal": {}, "pose": {"init_perturbation": InitPerturbation(0.05, 10.0)},
                   "obs": {"obs_noise": ObsNoise(0.002)}}
    assert list(robustness_settings([], 0.05, 0.0, 0.002)) == ["pose+obs"]  # the flags' one setting
    assert robustness_settings([], 0.0, 0.0, 0.0) == {"nominal": {}}
    with pytest.raises(ValueError, match="valid: nominal, pose, obs"):
        robustness_settings(["wind"], 0.05, 10.0, 0.0)
    with pytest.raises(ValueError, match="config.obs_noise"):
        robustness_settings(["obs"], 0.05, 10.0, 0.0)


def test_chosen_k_per_stage_counts_steps_before_success_only():
    from aloha_jax.eval.report import chunk_sizes_by_stage as by_stage

    k = np.array([[30, 30, 10, 5, 5, 30], [30, 10, 10, 10, 10, 10]])
    reward = np.array([[0, 0, 1, 1, 4, 4], [0, 1, 1, 2, 2, 2]], np.float32)
    out = by_stage(k, reward, np.array([5, 6]), (5, 10, 30))
    # Episode 0 stops at its success (step 5): its last step is not counted.
    assert out["0"] == {"steps": 3, "5": 0.0, "10": 0.0, "30": 1.0}
    assert out["1"] == {"steps": 4, "5": 0.25, "10": 0.75, "30": 0.0}
    assert out["2"]["steps"] == 3 and out["4"] == {"steps": 1, "5": 1.0, "10": 0.0, "30": 0.0}
    assert by_stage(k[:1], np.full((1, 6), 0.87, np.float32), np.array([6]), (5, 10, 30)).keys() == {"0.8"}


def test_image_config_on_aloha_is_the_papers_three_views_into_a_vit_base():
    import envs
    from aloha_jax.policies.adaptive import config as adaptive_config
    from aloha_jax.utils import overrides
    from experiments.configs import adaptive

    c = adaptive.get_config("transport_place,image")
    env = overrides.parse(envs.get_default_config(c.env), c.env_config, c.env)
    assert c.obs_type == "pixels_agent_pos"
    assert tuple(env["cameras"]) == ("top", "left_wrist", "right_wrist") and tuple(env["image_size"]) == (224, 224)
    p = c.policy
    assert (p.vit_patch, p.vit_dim, p.vit_layers, p.vit_heads, p.vit_ff, p.embed_dim) == (16, 768, 12, 12, 3072, 768)
    small = adaptive.get_config("transport_place,image,runlocal")
    assert tuple(overrides.parse(envs.get_default_config(c.env), small.env_config, c.env)["image_size"]) == (32, 32)
    adaptive_config.validate(small.policy)
    p.vit_heads = 5
    with pytest.raises(ValueError, match="vit_dim 768 must be a multiple of vit_heads 5"):
        adaptive_config.validate(p)


def test_adaptive_mlp_uses_the_papers_relu_and_gelu_as_an_option():
    """The same weights give different chunks under relu (the default, the paper's) and gelu."""
    policy, data = _labelled_data("adaptive", **TINY["adaptive"])
    gelu, _ = _labelled_data("adaptive", **TINY["adaptive"], activation="gelu")
    assert policy.config.activation == "relu"
    batch = data.gather(jnp.arange(4))
    params = policy.init(jax.random.PRNGKey(0), batch)
    hist = jax.tree.map(lambda x: x[0], batch["obs"])
    a = policy.sample_chunk(params, hist, jax.random.PRNGKey(0), 1)
    b = gelu.sample_chunk(params, hist, jax.random.PRNGKey(0), 1)
    assert float(jnp.max(jnp.abs(a - b))) > 1e-3
    with pytest.raises(ValueError, match="unknown adaptive activation 'tanh'; valid: \\['relu', 'gelu'\\]"):
        _labelled_data("adaptive", **TINY["adaptive"], activation="tanh")


def test_nan_trace_measures_commands_out_of_range_up_to_the_freeze():
    from aloha_jax.eval import diagnose

    action = np.zeros((2, 5, 3), np.float32)
    action[0, 1, 0] = 1.5  # 0.5 beyond the first joint's range [-1, 1]
    action[0, 3, 1] = 9.0  # after episode 0 froze: not counted
    action[1, :, 2] = 5.0  # the gripper command is not a checked joint
    state = np.cumsum(np.ones((2, 5, 2), np.float32), axis=1)
    state[0, 2:] = state[0, 2]  # episode 0 blew up after step 2: its state stays at the last finite one
    out = diagnose.nan_trace(action, state, [True, False], [-1.0] * 3, [1.0] * 3, [0, 1], dt=0.5, last=2)
    nan, fine = out["episodes"]
    assert nan["steps"] == 3 and fine["steps"] == 5
    assert nan["out_of_range_fraction"] == pytest.approx(1 / 3) and nan["max_excess"] == pytest.approx(0.5)
    assert nan["out_of_range_fraction_last"] == pytest.approx(0.5)  # steps 1 and 2
    assert fine["out_of_range_fraction"] == 0.0 and fine["max_excess"] == 0.0
    assert nan["max_speed_last"] == pytest.approx(2.0) and fine["max_speed_last"] == pytest.approx(2.0)
    assert out["nan"]["episodes"] == 1 and out["finite"]["episodes"] == 1
