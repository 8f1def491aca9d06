"""ACT and Diffusion Policy shapes and learning; the trainer's resume, checkpoints and sharding."""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import pytest

from aloha_jax import policies, runs, train
from aloha_jax.data import dataset, normalize

TINY = {
    "diffusion": dict(down_dims=(16, 32), step_embed_dim=16, groups=4, horizon=8, action_horizon=4,
                      sampler="ddim", num_inference_steps=4),
    "act": dict(d_model=32, heads=2, ff_dim=64, enc_layers=1, dec_layers=1, cvae_layers=1, latent_dim=4,
                horizon=6, action_horizon=6, dropout=0.0, attention_dropout=0.0),
}


def synthetic(obs_dim=3, action_size=2, ends=(12, 20), images=False, seed=0):
    """A tiny dataset whose actions are a fixed function of the observation (learnable)."""
    rng = np.random.default_rng(seed)
    n = ends[-1]
    state = rng.uniform(-1, 1, (n, obs_dim)).astype(np.float32)
    action = np.stack([np.sin(3 * state[:, 0]), state[:, 1] * state[:, 2]][:action_size], -1).astype(np.float32)
    obs = state
    if images:
        obs = {"agent_pos": state, "pixels": rng.integers(0, 256, (n, 32, 32, 3)).astype(np.uint8)}
    return obs, action, np.asarray(ends)


def make(name, obs, action, ends, **over):
    cfg = policies.default_config(name)
    cfg.update({**TINY[name], **over})
    norm = normalize.fit(obs, action, cfg.norm_mode)
    policy = policies.make(cfg, norm, action.shape[-1])
    data = dataset.from_arrays(obs, action, ends, policy.obs_horizon, policy.horizon)
    return policy, data


def tconfig(**over):
    c = train.default_config()
    c.update({**dict(batch_size=8, num_steps=20, warmup_steps=2, lr=1e-3, steps_per_call=2, log_every=2,
                     ckpt_every=4, async_checkpoints=False), **over})
    return c


@pytest.mark.parametrize("name", ["diffusion", "act"])
def test_chunk_shapes_and_sampling(name):
    obs, action, ends = synthetic()
    policy, data = make(name, obs, action, ends)
    batch = data.gather(jnp.arange(4))
    params = jax.jit(policy.init)(jax.random.PRNGKey(0), batch)
    loss, metrics = policy.loss(params, batch, jax.random.PRNGKey(1))
    assert loss.shape == () and np.isfinite(float(loss)) and "loss" in metrics
    hist = jax.tree.map(lambda x: x[0], batch["obs"])
    sample = jax.jit(policy.sample_chunk, static_argnums=3)
    chunks = sample(params, hist, jax.random.PRNGKey(2), 5)
    assert chunks.shape == (5, policy.chunk_size, 2)
    assert policy.chunk_size == policy.horizon - policy.obs_horizon + 1
    # Several samples differ (prior latents / fresh noise); the same key repeats them exactly.
    assert float(jnp.std(chunks, axis=0).mean()) > 1e-4
    np.testing.assert_array_equal(np.asarray(chunks), np.asarray(sample(params, hist, jax.random.PRNGKey(2), 5)))
    if name == "diffusion":  # warmstart's start: the chunk diffused to the first timestep, not the clean chunk
        warm, noise = policy.init_noise_from(chunks[0], jax.random.PRNGKey(3))
        x0 = policy.normalizer.normalize("action", chunks[0])
        a = float(policy.ac[policy.timesteps()[0]])
        assert warm.shape == noise.shape == (policy.horizon, 2) and 0 < a < 0.5
        np.testing.assert_allclose(warm[policy.obs_horizon - 1:], np.sqrt(a) * x0 + np.sqrt(1 - a) * noise[policy.obs_horizon - 1:],
                                   rtol=1e-5, atol=1e-5)
        clean = jnp.concatenate([jnp.repeat(x0[:1], policy.obs_horizon - 1, axis=0), x0])
        assert float(jnp.std(warm - clean)) > 0.3  # far from the clean chunk
        # the whole prediction, past step first; DDIM timesteps leading (from 0) or trailing (from T - 1)
        full = jax.jit(lambda p, h, k: policy.sample_chunk(p, h, k, 5, with_past=True))(params, hist, jax.random.PRNGKey(2))
        np.testing.assert_allclose(np.asarray(full[:, policy.past_steps:]), np.asarray(chunks), atol=1e-6)
        assert full.shape == (5, policy.horizon, 2) and policy.past_steps == policy.obs_horizon - 1
        trailing = policies.make(ml_collections.ConfigDict({**policy.config.to_dict(), "timestep_spacing": "trailing"}), policy.normalizer, 2)
        assert policy.timesteps().tolist() == [75, 50, 25, 0] and trailing.timesteps().tolist() == [99, 74, 49, 24]
        with pytest.raises(ValueError, match="timestep_spacing"):
            policies.make(ml_collections.ConfigDict({**policy.config.to_dict(), "timestep_spacing": "middle"}), policy.normalizer, 2)
    if name == "act":  # one chunk: z = 0 (the prior mean) whatever the key
        np.testing.assert_array_equal(np.asarray(sample(params, hist, jax.random.PRNGKey(1), 1)),
                                      np.asarray(sample(params, hist, jax.random.PRNGKey(7), 1)))
    with pytest.raises(ValueError, match="must be"):
        policy.loss(params, dict(batch, action=batch["action"][:, :-1]), jax.random.PRNGKey(1))
    with pytest.raises(ValueError, match="obs_history"):
        policy.sample_chunk(params, jax.tree.map(lambda x: jnp.concatenate([x, x, x]), hist), jax.random.PRNGKey(0), 1)


@pytest.mark.parametrize("kernel,strides,padding", [(5, 1, 2), (3, 2, 1), (1, 1, 0)])
def test_unet_convolution_is_flax_conv(kernel, strides, padding):
    """Every `conv_impl` is flax's Conv: the same parameters, the same result."""
    import flax.linen as nn

    from aloha_jax.policies.nets import unet1d

    x = jax.random.normal(jax.random.PRNGKey(0), (3, 16, 6))
    flax_conv = nn.Conv(4, (kernel,), strides=(strides,), padding=padding)
    p_flax = flax_conv.init(jax.random.PRNGKey(1), x)
    p = jax.tree.map(lambda a: a + 0.1, p_flax)  # a non-zero bias too
    want = flax_conv.apply(p, x)
    for impl in unet1d.CONV_IMPLS:
        ours = unet1d.Conv(4, kernel, strides, padding, impl=impl)
        jax.tree.map(np.testing.assert_array_equal, ours.init(jax.random.PRNGKey(1), x), p_flax)  # names, shapes, values
        np.testing.assert_allclose(ours.apply(p, x), want, atol=1e-5, err_msg=impl)
    with pytest.raises(ValueError, match="unknown conv_impl"):
        unet1d.Conv(4, kernel, impl="nhwc").init(jax.random.PRNGKey(1), x)


@pytest.mark.parametrize("name", ["diffusion", "act"])
def test_bfloat16_computes_in_bf16_on_float32_weights_and_agrees(name):
    """`policy.dtype="bfloat16"`: the same float32 parameters, matmuls and convolutions in bf16
    (normalisation statistics stay float32 in flax). Stated tolerance on this toy: chunks within
    0.05 of the float32 policy's (actions span [-1, 1]), the loss within 1%; and they do differ,
    so the bf16 path ran."""
    obs, action, ends = synthetic()
    p32, data = make(name, obs, action, ends)
    p16, _ = make(name, obs, action, ends, dtype="bfloat16")
    batch = data.gather(jnp.arange(8))
    params = jax.jit(p32.init)(jax.random.PRNGKey(0), batch)
    assert {x.dtype for x in jax.tree.leaves(params)} == {jnp.dtype("float32")}
    hist = jax.tree.map(lambda x: x[0], batch["obs"])
    a, b = (p.sample_chunk(params, hist, jax.random.PRNGKey(2), 4) for p in (p32, p16))
    diff = float(jnp.max(jnp.abs(a - b)))
    assert b.dtype == jnp.float32 and 1e-4 < diff < 0.05, diff
    l32, l16 = (float(p.loss(params, batch, jax.random.PRNGKey(1))[0]) for p in (p32, p16))
    assert abs(l16 - l32) < 0.01 * abs(l32) and l16 != l32, (l32, l16)


def test_act_dropout_switches_act_where_they_say():
    """`dropout` (residual / feed-forward) and `attention_dropout` (attention weights) each make
    the training-mode forward differ from the evaluation one; with both 0 the two agree, which is
    what the ALOHA state configs train with (experiments/configs/act_aloha.py: the deterministic
    network otherwise missed its own training demos)."""
    obs, action, ends = synthetic()
    for over, differs in [(dict(), False), (dict(dropout=0.3), True), (dict(attention_dropout=0.3), True)]:
        policy, data = make("act", obs, action, ends, **over)
        batch = data.gather(jnp.arange(4))
        params = jax.jit(policy.init)(jax.random.PRNGKey(0), batch)
        images, state = policy._inputs(batch["obs"])
        z = jnp.zeros((4, policy.config.latent_dim))
        det = policy.net.apply(params, z, images, state, False)[0]
        sto = policy.net.apply(params, z, images, state, True, rngs={"dropout": jax.random.PRNGKey(1)})[0]
        assert bool(jnp.any(jnp.abs(det - sto) > 1e-6)) == differs, over
    assert policies.default_config("act").attention_dropout == 0.1  # ACT's recipe stays the default


@pytest.mark.parametrize("name", ["diffusion", "act"])
def test_image_observations(name):
    obs, action, ends = synthetic(images=True)
    policy, data = make(name, obs, action, ends)
    batch = data.gather(jnp.arange(2))
    params = jax.jit(policy.init)(jax.random.PRNGKey(0), batch)
    assert any("backbone" in "/".join(map(str, p)) for p, _ in jax.tree_util.tree_leaves_with_path(params))
    hist = jax.tree.map(lambda x: x[0], batch["obs"])
    assert policy.sample_chunk(params, hist, jax.random.PRNGKey(1), 2).shape == (2, policy.chunk_size, 2)


def test_random_shift_reaches_the_training_step():
    """With train.random_shift the update sees shifted images: its gradients (so the parameters
    after one call of two steps; the warm-up's lr is 0 at the first) differ from the unshifted
    run's, and the shift is seeded like the rest."""
    obs, action, ends = synthetic(images=True)
    policy, data = make("act", obs, action, ends, backbone_width=8)
    start = train.Trainer(tconfig(), policy, data).init_state
    steps = lambda **over: train.Trainer(tconfig(ema_decay=0.0, **over), policy, data).update(start())[0].params
    plain, shifted, again = steps(), steps(random_shift=4), steps(random_shift=4)
    diff = lambda a, b: max(float(jnp.abs(x - y).max()) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    assert diff(plain, shifted) > 0 and diff(shifted, again) == 0


def test_act_reads_gym_aloha_nested_pixels_as_its_dataset_stores_them():
    """A dataset stores {"pixels": {"top": ...}} as obs.pixels.top (flat keys); the env hands the
    policy the nested dict. Both reach the same normalised inputs and the same chunk, and
    backbone_width sets the camera features' width."""
    rng = np.random.default_rng(0)
    flat = {"agent_pos": rng.normal(size=(12, 14)).astype(np.float32),
            "pixels.top": rng.integers(0, 256, (12, 32, 32, 3)).astype(np.uint8),
            "pixels.left_wrist": rng.integers(0, 256, (12, 32, 32, 3)).astype(np.uint8)}
    nested = {"agent_pos": flat["agent_pos"], "pixels": {"top": flat["pixels.top"], "left_wrist": flat["pixels.left_wrist"]}}
    assert normalize.flatten_obs(nested).keys() == flat.keys()
    action = rng.normal(size=(12, 14)).astype(np.float32)
    norm = normalize.fit(flat, action, "meanstd")
    c = policies.default_config("act")
    c.horizon = c.action_horizon = 4
    c.d_model, c.ff_dim, c.heads, c.enc_layers, c.cvae_layers, c.backbone_width = 32, 64, 2, 1, 1, 8
    policy = policies.make(c, norm, 14)
    data = dataset.from_arrays(flat, action, np.array([12]), 1, 4)
    params = jax.jit(policy.init)(jax.random.PRNGKey(0), data.gather(jnp.arange(2)))
    proj = [x for p, x in jax.tree_util.tree_leaves_with_path(params) if "feat_proj" in str(p) and x.ndim == 4]
    assert proj and proj[0].shape[-2] == 8 * 8  # ResNet-18 stages at width 8: last stage 64 channels
    hist = lambda obs: jax.tree.map(lambda x: x[3:4], obs)
    a = policy.sample_chunk(params, hist(flat), jax.random.PRNGKey(1), 1)
    b = policy.sample_chunk(params, hist(nested), jax.random.PRNGKey(1), 1)
    np.testing.assert_array_equal(a, b)
    assert float(jnp.abs(a - policy.sample_chunk(params, hist({**flat, "pixels.top": flat["pixels.top"][::-1]}),
                                                 jax.random.PRNGKey(1), 1)).max()) > 0  # the image matters


@pytest.mark.parametrize("name", ["diffusion", "act"])
def test_overfitting_a_tiny_dataset_cuts_the_loss_tenfold(name):
    obs, action, ends = synthetic(ends=(16,))
    over = {"down_dims": (32, 64), "step_embed_dim": 32} if name == "diffusion" else {}
    policy, data = make(name, obs, action, ends, **over)
    trainer = train.Trainer(tconfig(num_steps=400, steps_per_call=100, log_every=100, ckpt_every=100,
                                    batch_size=16, lr=3e-3, warmup_steps=20, ema_decay=0.0), policy, data)
    everything = data.gather(jnp.arange(data.num_windows))
    # The loss on every window with one fixed key (noise levels, latents), before and after.
    probe = jax.jit(lambda p: jnp.mean(jax.vmap(lambda k: policy.loss(p, everything, k, train=False)[0])(
        jax.random.split(jax.random.PRNGKey(9), 8))))
    state = trainer.init_state()
    first = float(probe(state.params))
    for _ in range(4):
        state, _ = trainer.update(state)
    last = float(probe(state.params))
    assert last < first / 10, (first, last)


def _tiny_trainer(**over):
    obs, action, ends = synthetic()
    policy, data = make("diffusion", obs, action, ends)
    return train.Trainer(tconfig(**over), policy, data), policy


@pytest.fixture(scope="module")
def trainer():
    """One Trainer (one compile of its update) for the resume, time-budget and checkpoint tests,
    with a policy sized for Push-T (5-D obs, 2-D actions) so that its run folder loads as one.
    Each test runs it on its own folder, starting from what is on disk, as a fresh process would."""
    obs, action, ends = synthetic(obs_dim=5)
    policy, data = make("diffusion", obs, action, ends)
    return train.Trainer(tconfig(num_steps=12, keep=2, keep_steps=(4,)), policy, data)


def test_resume_matches_an_uninterrupted_run(trainer, tmp_path):
    straight = trainer.run(str(tmp_path / "a"), {"x": 1}, progress=False)
    trainer.run(str(tmp_path / "b"), {"x": 1}, progress=False, stop_after=6)  # "killed" after step 6
    resumed = trainer.run(str(tmp_path / "b"), {"x": 1}, progress=False)
    assert int(resumed.step) == int(straight.step) == 12
    for a, b in zip(jax.tree.leaves(straight.params), jax.tree.leaves(resumed.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(straight.ema_params), jax.tree.leaves(resumed.ema_params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    lines = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 6 and '"loss"' in lines[0]


def test_max_seconds_stops_with_a_checkpoint_and_the_compile_is_logged(trainer, tmp_path):
    c = trainer.config
    try:
        c.max_seconds = 1e-6
        state = trainer.run(str(tmp_path / "r"), {"x": 1}, progress=False)
        stopped = int(state.step)
        assert stopped < c.num_steps  # the budget, counted after the first (compiling) call, ran out early
        assert str(stopped) in os.listdir(tmp_path / "r" / "checkpoints")
        first = json.loads((tmp_path / "r" / "metrics.jsonl").read_text().splitlines()[0])
        assert first["first_call_s"] > 0 and "steps_per_s" in first
        # stop_step replays that time-cut run exactly (its lr schedule still spans num_steps),
        # and a resume past stop_step trains no further.
        c.max_seconds, c.stop_step = 0.0, stopped
        replay = trainer.run(str(tmp_path / "s"), {"x": 1}, progress=False)
        assert int(replay.step) == stopped
        for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(replay.params)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert int(trainer.run(str(tmp_path / "s"), {"x": 1}, progress=False).step) == stopped
    finally:
        c.max_seconds, c.stop_step = 0.0, 0
    with pytest.raises(ValueError, match="stop_step"):
        train.check_config(tconfig(num_steps=400, stop_step=401))


def test_checkpoints_round_trip_and_bad_ones_fail_clearly(trainer, tmp_path):
    policy = trainer.policy
    cfg = ml_collections.ConfigDict({"env": "pusht", "obs_type": "state", "policy": policy.config.to_dict(),
                                     "eval": {"weights": "ema"}})
    run = str(tmp_path / "run")  # a run folder as experiments.train writes it
    runs.write(run, cfg, policy.normalizer)
    state = trainer.run(run, {"x": 1}, progress=False)
    kept = sorted(int(d) for d in os.listdir(os.path.join(run, "checkpoints")) if d.isdigit())
    # the last two, the best by loss, and step 4 for good (keep_steps: BID's early checkpoint)
    assert kept[-2:] == [8, 12] and kept[0] == 4 and len(kept) <= 4
    _, _, loaded_policy, params, step = runs.load(run, "ema")
    assert step == 12
    for a, b in zip(jax.tree.leaves(state.ema_params), jax.tree.leaves(params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    _, _, _, raw, _ = runs.load(run, "params", step=8)
    assert not all(np.array_equal(np.asarray(a), np.asarray(b))
                   for a, b in zip(jax.tree.leaves(raw), jax.tree.leaves(params)))
    with pytest.raises(ValueError, match="no checkpoint at step 5"):
        runs.load(run, "ema", step=5)
    with pytest.raises(ValueError, match="unknown weights"):
        runs.load(run, "best")
    with pytest.raises(ValueError, match="no trained run"):
        runs.load(str(tmp_path / "nothing"))
    # Corrupt the latest checkpoint's array data: a clear error, no crash dump.
    for root, _, files in os.walk(os.path.join(run, "checkpoints", "12")):
        for f in files:
            p = os.path.join(root, f)
            with open(p, "wb") as fh:
                fh.write(b"\x00garbage")
    with pytest.raises(ValueError, match="cannot (open|restore) checkpoint"):
        runs.load(run, "ema")
    with pytest.raises(ValueError, match="cannot (open|restore) checkpoint"):
        trainer.run(run, {"x": 1}, progress=False)


def test_bad_train_config_is_rejected():
    obs, action, ends = synthetic()
    policy, data = make("diffusion", obs, action, ends)
    with pytest.raises(ValueError, match="multiple of steps_per_call"):
        train.Trainer(tconfig(log_every=3), policy, data)
    bad = tconfig()
    with bad.unlocked():
        bad.lr_typo = 1.0
    with pytest.raises(ValueError, match="unknown train config key"):
        train.Trainer(bad, policy, data)
    with pytest.raises(ValueError, match="random_shift .* the dataset has none"):
        train.Trainer(tconfig(random_shift=4), policy, data)
    with pytest.raises(ValueError, match="random_shift .* whole number"):
        train.Trainer(tconfig(random_shift=-2), policy, data)
    cfg = policies.default_config("act")
    with cfg.unlocked():
        cfg.chunk = 5
    with pytest.raises(ValueError, match="unknown act policy config key"):
        policies.make(cfg, policy.normalizer, 2)
    with pytest.raises(ValueError, match="unknown policy"):
        policies.default_config("vqbet9")


def test_flop_count_falls_back_to_the_jaxpr_when_the_hlo_has_none(monkeypatch):
    """The benchmarks' TFLOP/s columns: a backend whose cost analysis has no FLOPs (jax 0.11's GPU
    lowering) still gets the matmul's 2*M*N*K."""
    import jax.numpy as jnp
    from jax import stages

    from benchmarks.flops import hlo_flops

    a, b = jnp.ones((8, 16)), jnp.ones((16, 4))
    assert hlo_flops(jnp.matmul, a, b) == 2 * 8 * 16 * 4
    monkeypatch.setattr(stages.Lowered, "cost_analysis", lambda self: {})
    assert hlo_flops(jnp.matmul, a, b) == 2 * 8 * 16 * 4


def test_traffic_floor_counts_the_state_twice_and_the_gradients_twice():
    """benchmarks.train_throughput's floor for AdamW with EMA: parameters, EMA and the two moments
    read and written, gradients written and read: 10 parameter-sized fp32 trees, plus the
    scalars (step, Adam's count, the schedule's)."""
    from benchmarks.train_throughput import traffic_floor_bytes

    trainer, _ = _tiny_trainer()
    state = trainer.init_state()
    param_bytes = sum(x.nbytes for x in jax.tree.leaves(state.params))
    assert 10 * param_bytes <= traffic_floor_bytes(state) <= 10 * param_bytes + 256
