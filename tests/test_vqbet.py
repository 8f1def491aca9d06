"""VQ-BeT: the residual quantiser (nearest codes, EMA codebooks that fit a toy set, the
reference's straight-through gradients), the VQ-VAE, the GPT and its losses, and the policy: its
token layout and chunks, sampling at a temperature, the two training stages in the project's
trainer (resumable across them), and the fused rollout with every decoder it takes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def test_layers_quantise_what_the_previous_left_and_decode_sums_them():
    from aloha_jax.policies.vqbet import rvq

    state = rvq.init(jax.random.PRNGKey(0), 2, 16, 8)
    x = jax.random.normal(jax.random.PRNGKey(1), (32, 8)) * 0.05
    codes, q, residuals = rvq.quantize(state, x)
    books = np.asarray(state["codebook"])
    first = np.argmin(((np.asarray(x)[:, None] - books[0][None]) ** 2).sum(-1), 1)
    np.testing.assert_array_equal(codes[:, 0], first)
    np.testing.assert_allclose(residuals[1], x - books[0][first], atol=1e-6)
    np.testing.assert_allclose(q, books[0][codes[:, 0]] + books[1][codes[:, 1]], atol=1e-6)


def test_ema_codebooks_fit_a_two_level_toy_set():
    """Points = one of 4 coarse centres + one of 4 fine offsets: 2 layers of 4 codes, fitted by
    EMA updates alone, reconstruct them to a small fraction of their spread."""
    from aloha_jax.policies.vqbet import rvq

    rng = np.random.default_rng(0)
    coarse = rng.normal(size=(4, 6)) * 2.0
    fine = rng.normal(size=(4, 6)) * 0.3
    pick = lambda n: coarse[rng.integers(0, 4, n)] + fine[rng.integers(0, 4, n)] + 0.01 * rng.normal(size=(n, 6))
    state = rvq.init(jax.random.PRNGKey(0), 2, 4, 6)
    # start the codes on data points, as any codebook that sees data soon is
    state = dict(state, codebook=state["codebook"].at[0].set(jnp.asarray(pick(4))))
    state["embed_sum"] = state["codebook"]
    def step(s, x):
        codes, _, residuals = rvq.quantize(s, x)
        return rvq.ema_update(s, residuals, codes)

    step = jax.jit(step)
    for _ in range(300):
        state = step(state, jnp.asarray(pick(256), jnp.float32))
    x = jnp.asarray(pick(512), jnp.float32)
    _, q, _ = rvq.quantize(state, x)
    err = float(jnp.mean(jnp.linalg.norm(q - x, axis=-1)))
    spread = float(jnp.mean(jnp.linalg.norm(x - x.mean(0), axis=-1)))
    one_layer = float(jnp.mean(jnp.linalg.norm(state["codebook"][0][rvq.quantize(state, x)[0][:, 0]] - x, axis=-1)))
    assert err < 0.25 * spread and err < one_layer, (err, one_layer, spread)


def test_straight_through_gradient_is_the_references():
    """d quantised / d x is L times the identity (each layer's estimate of its own residual), and
    the commitment loss's gradient pulls x towards its codes."""
    from aloha_jax.policies.vqbet import rvq

    state = rvq.init(jax.random.PRNGKey(0), 2, 16, 4)
    x = jax.random.normal(jax.random.PRNGKey(1), (5, 4)) * 0.05
    w = jax.random.normal(jax.random.PRNGKey(2), (5, 4))

    def out(x):
        codes, _, residuals = rvq.quantize(state, x)
        return jnp.sum(w * rvq.quantized_with_gradient(residuals, state, codes))

    np.testing.assert_allclose(jax.grad(out)(x), 2.0 * w, rtol=1e-6)
    codes, q, _ = rvq.quantize(state, x)
    np.testing.assert_allclose(rvq.quantized_with_gradient(rvq.quantize(state, x)[2], state, codes), q, atol=1e-6)
    g = jax.grad(lambda x: rvq.commitment_loss(rvq.quantize(state, x)[2], state, codes))(x)
    assert float(jnp.sum(g * (x - q))) > 0  # descending the loss moves x towards its codes


def test_vqvae_reconstructs_toy_chunks():
    """Chunks [5, 2] from 16 smooth prototypes (each the sum of one of 4 coarse and one of 4
    fine shapes, as two residual layers can code them) plus small noise: after training, the
    VQ-VAE reconstructs held-out chunks with an L1 error far below their spread."""
    import optax

    from aloha_jax.policies.vqbet import rvq, vqvae

    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 5)[:, None]
    coarse = np.stack([np.concatenate([np.sin(a + 3 * t), np.cos(b + 2 * t)], 1) for a, b in rng.normal(size=(4, 2))])
    fine = 0.25 * rng.normal(size=(4, 5, 2))
    pick = lambda n: (coarse[rng.integers(0, 4, n)] + fine[rng.integers(0, 4, n)]
                      + 0.02 * rng.normal(size=(n, 5, 2))).astype(np.float32)
    model = vqvae.VQVAE(chunk=5, action_size=2)
    params, books = vqvae.init(model, jax.random.PRNGKey(0))
    tx = vqvae.optimizer()

    @jax.jit
    def step(params, opt, books, chunks):  # the training's order: gradients, then the codebooks' EMA
        (total, (codes, residuals, metrics)), grads = jax.value_and_grad(
            lambda p: vqvae.loss(model, p, books, chunks), has_aux=True)(params)
        updates, opt = tx.update(grads, opt, params)
        books = rvq.ema_update(books, jax.lax.stop_gradient(residuals), codes)
        return optax.apply_updates(params, updates), opt, books, metrics

    opt = tx.init(params)
    for _ in range(1500):
        params, opt, books, m = step(params, opt, books, jnp.asarray(pick(256)))
    x = jnp.asarray(pick(512))
    _, (codes, _, metrics) = vqvae.loss(model, params, books, x)
    spread = float(jnp.mean(jnp.abs(x - x.mean(0))))
    assert float(metrics["recon_l1"]) < 0.2 * spread, (float(metrics["recon_l1"]), spread)
    assert len(np.unique(np.asarray(codes), axis=0)) >= 8  # the codes tell the prototypes apart


def test_config_is_the_released_push_t_one_and_rejects_contradictions():
    import pytest

    from aloha_jax.policies import vqbet

    c = vqbet.default_config()
    assert (c.obs_horizon, c.action_pred_tokens, c.chunk_size, c.vq_layers, c.vq_codes, c.vq_dim) == (5, 7, 5, 2, 16, 256)
    vqbet.validate(c)
    for field, value, match in (("gpt_heads", 7, "divisible"), ("horizon", 16, "horizon"), ("action_horizon", 6, "action_horizon"),
                                ("gpt_block_size", 15, "gpt_block_size"), ("temperature", -1.0, "temperature")):
        bad = c.copy_and_resolve_references()
        setattr(bad, field, value)
        with pytest.raises(ValueError, match=match):
            vqbet.validate(bad)


def test_gpt_is_causal_and_sized():
    """Changing a later token leaves every earlier output as it was; a later output moves."""
    from aloha_jax.policies.vqbet import gpt

    net = gpt.GPT(width=32, heads=4, layers=2, out=16, block_size=12)
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 10, 7))
    params = net.init(jax.random.PRNGKey(1), x)
    y = net.apply(params, x)
    y2 = net.apply(params, x.at[:, 6].add(1.0))
    assert y.shape == (2, 10, 16)
    np.testing.assert_allclose(y2[:, :6], y[:, :6], atol=1e-6)
    assert float(jnp.abs(y2[:, 6:] - y[:, 6:]).max()) > 1e-3
    import pytest

    with pytest.raises(ValueError, match="block_size"):
        net.apply(params, jnp.zeros((1, 13, 7)))


def test_focal_loss_and_code_sampling():
    """Focal loss at gamma 0 is cross-entropy and shrinks for confident rows at gamma 2; sampling
    at temperature 0 is the argmax, and at a temperature draws several codes."""
    from aloha_jax.policies.vqbet import gpt

    logits = jax.random.normal(jax.random.PRNGKey(0), (64, 16)) * 3
    target = jnp.argmax(logits, -1)
    ce = -jnp.mean(jnp.take_along_axis(jax.nn.log_softmax(logits), target[:, None], 1))
    np.testing.assert_allclose(gpt.focal_loss(logits, target, 0.0), ce, rtol=1e-6)
    assert float(gpt.focal_loss(logits, target, 2.0)) < 0.5 * float(ce)
    np.testing.assert_array_equal(gpt.sample_codes(jax.random.PRNGKey(1), logits, 0.0), target)
    draws = jax.vmap(lambda k: gpt.sample_codes(k, logits[0], 1.0))(jax.random.split(jax.random.PRNGKey(2), 200))
    assert len(np.unique(np.asarray(draws))) > 1
    cold = jax.vmap(lambda k: gpt.sample_codes(k, logits[0], 0.01))(jax.random.split(jax.random.PRNGKey(2), 200))
    assert np.all(np.asarray(cold) == int(target[0]))


TINY = dict(gpt_layers=1, gpt_heads=2, gpt_width=32, gpt_output_dim=32, vq_dim=16, vq_hidden=(32, 32), vq_steps=4,
            gpt_dropout=0.0)


def tiny_policy(obs_dim=5, n=64, **over):
    """-> (policy, dataset): a tiny VQ-BeT over a smooth random walk (obs [obs_dim], actions [2] in
    Push-T's pixel range)."""
    from aloha_jax import policies
    from aloha_jax.data import dataset, normalize

    cfg = policies.default_config("vqbet")
    cfg.update({**TINY, **over})
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 512, (n, obs_dim)).astype(np.float32)
    action = (256 + np.cumsum(rng.normal(0, 10, (n, 2)), 0)).astype(np.float32)
    policy = policies.make(cfg, normalize.fit(obs, action, cfg.norm_mode), 2)
    return policy, dataset.from_arrays(obs, action, np.asarray([n // 2, n]), policy.obs_horizon, policy.horizon)


def test_policy_tokens_chunks_and_temperature():
    """The current query's chunk [N, 5, A]; N draws differ at a temperature and repeat with the
    key; at temperature 0 every draw is the most likely code pair's; a later observation moves no
    earlier query's features (the causal layout); camera observations are refused."""
    import pytest

    from aloha_jax import policies
    from aloha_jax.policies.vqbet import model

    policy, data = tiny_policy(temperature=1.0)
    batch = data.gather(jnp.arange(4))
    params = jax.jit(policy.init)(jax.random.PRNGKey(0), batch)
    assert (policy.chunk_size, policy.horizon, policy.past_steps, policy.action_horizon) == (5, 15, 0, 5)
    hist = jax.tree.map(lambda x: x[0], batch["obs"])
    sample = jax.jit(policy.sample_chunk, static_argnums=3)
    chunks = sample(params, hist, jax.random.PRNGKey(1), 64)
    assert chunks.shape == (64, 5, 2) and np.isfinite(np.asarray(chunks)).all()
    assert len(np.unique(np.asarray(chunks[:, 0, 0]))) > 4  # several code pairs drawn
    np.testing.assert_array_equal(chunks, sample(params, hist, jax.random.PRNGKey(1), 64))
    greedy = policies.make(policy.config.copy_and_resolve_references(), policy.normalizer, 2)
    greedy.config.temperature = 0.0
    g = jax.jit(greedy.sample_chunk, static_argnums=3)(params, hist, jax.random.PRNGKey(5), 8)
    assert float(jnp.abs(g - g[:1]).max()) == 0.0
    state = policy._state(batch["obs"][:1])
    f = lambda s: policy.net.apply({"params": params["params"]}, s, policy.queries, method=model._Net.features)
    a, b = f(state), f(state.at[:, -1].add(1.0))
    assert a.shape == (1, 5 + 7 - 1, 32)
    np.testing.assert_allclose(a[:, :4], b[:, :4], atol=1e-6)  # queries before the changed step
    assert float(jnp.abs(a[:, 4:] - b[:, 4:]).max()) > 1e-4
    for step in (0, 10):  # the VQ-VAE's loss, then the GPT's
        loss, metrics = policy.loss(params, batch, jax.random.PRNGKey(2), step=jnp.int32(step))
        assert np.isfinite(float(loss)) and set(metrics) >= {"loss", "recon_l1", "focal_primary", "offset_l1"}
        assert (float(metrics["recon_l1"]) > 0) == (step == 0) and (float(metrics["offset_l1"]) > 0) == (step > 0)
    with pytest.raises(ValueError, match="state observations only"):
        policy._state({"pixels": jnp.zeros((1, 5, 8, 8, 3), jnp.uint8), "agent_pos": jnp.zeros((1, 5, 2))})


def _leaves(tree, where):
    return [x for p, x in jax.tree_util.tree_flatten_with_path(tree)[0] if where(jax.tree_util.keystr(p))]


def test_two_stages_train_their_own_parameters_and_resume_across_the_switch(tmp_path):
    """Steps < vq_steps move only the VQ-VAE and (by EMA) the codebooks; later steps only the
    GPT, projector, query token and heads; a run stopped in the first stage and resumed equals
    one that never stopped."""
    from aloha_jax import train

    policy, data = tiny_policy()
    c = train.default_config()
    c.update(dict(batch_size=8, num_steps=8, warmup_steps=1, steps_per_call=2, log_every=2, ckpt_every=2,
                  ema_decay=0.0, grad_clip=10.0, async_checkpoints=False))
    trainer = train.Trainer(c, policy, data)
    state = trainer.init_state()
    p0 = jax.device_get(state.params)  # the update donates the state's buffers
    for _ in range(2):
        state, m = trainer.update(state)
    assert int(state.step) == 4 and float(m["recon_l1"]) > 0
    p1 = jax.device_get(state.params)
    for _ in range(2):
        state, m = trainer.update(state)
    assert float(m["offset_l1"]) > 0 and float(m["recon_l1"]) == 0
    p2 = jax.device_get(state.params)
    vq = lambda k: "vqvae" in k or "codebooks" in k
    changed = lambda a, b, where: [float(np.abs(x - y).max()) > 0 for x, y in zip(_leaves(a, where), _leaves(b, where))]
    assert all(changed(p0, p1, vq)) and not any(changed(p0, p1, lambda k: not vq(k)))
    assert not any(changed(p1, p2, vq)) and all(changed(p1, p2, lambda k: not vq(k)))
    straight = trainer.run(str(tmp_path / "a"), {"x": 1}, progress=False)
    trainer.run(str(tmp_path / "b"), {"x": 1}, progress=False, stop_after=2)
    resumed = trainer.run(str(tmp_path / "b"), {"x": 1}, progress=False)
    assert int(resumed.step) == 8
    jax.tree.map(np.testing.assert_array_equal, straight.params, resumed.params)


def test_vqbet_runs_in_the_fused_rollout_with_every_decoder_it_takes(pusht):
    """Push-T (state) with a tiny random VQ-BeT and its early-step copy as BID's weak policy:
    open and closed loop, temporal ensembling, EMA and BID each run a sweep cell, finite, and the
    diffusion-only decoders are refused by name."""
    import pytest

    from aloha_jax import decoding
    from aloha_jax import eval as evaluation

    env = pusht[0]
    policy, data = tiny_policy(temperature=0.5)
    batch = data.gather(jnp.arange(2))
    params = jax.jit(policy.init)(jax.random.PRNGKey(0), batch)
    weak = jax.jit(policy.init)(jax.random.PRNGKey(1), batch)
    names = ["open_loop", "closed_loop", "temporal_ensemble", "ema", "bid"]
    decoders = {n: decoding.make(n, policy, defaults={"num_samples": 6}) for n in names}
    cells = evaluation.sweep(env, policy, params, decoders,
                             evaluation.Grid(noise_levels=(0.0, 1.0), episodes=2, batch_size=2, max_steps=12),
                             weak=(policy, weak))
    assert sorted({c["decoder"] for c in cells}) == sorted(names) and len(cells) == 2 * len(names)
    for c in cells:
        assert c["episodes"] == 2 and c["nan_episodes"] == 0, c
    for name in ("warmstart", "lowvar"):
        with pytest.raises(ValueError, match="diffusion policy"):
            decoding.make(name, policy)


def test_experiment_configs_build_and_their_contradictions_are_refused():
    """Every option of experiments/configs/pusht_vqbet.py gives a valid policy, train config and
    two-stage optimiser; a run no longer than its VQ-VAE stage, or a final lr fraction (the
    reference's cosine has none), is refused with a line naming the keys."""
    import pytest

    from aloha_jax import policies, train
    from aloha_jax.data import normalize
    from experiments.configs import pusht_vqbet

    norm = normalize.fit(np.zeros((4, 20), np.float32), np.arange(8, dtype=np.float32).reshape(4, 2), "minmax")
    for option in ("", "small", "runlocal"):
        c = pusht_vqbet.get_config(option)
        train.trainer.check_config(c.train)
        policy = policies.make(c.policy, norm, 2)
        tx, lr = policy.optimizer(c.train)
        assert c.policy.name == "vqbet" and c.eval.weights == "params" and c.train.ema_decay == 0
        assert float(lr(0)) == pytest.approx(c.policy.vq_lr) and float(lr(c.policy.vq_steps)) == 0.0  # the GPT stage warms up
        assert c.train.num_steps > max(c.train.keep_steps) > c.policy.vq_steps  # the weak checkpoint is a GPT one
    c = pusht_vqbet.get_config("runlocal")
    policy = policies.make(c.policy, norm, 2)
    for key, value, match in (("num_steps", c.policy.vq_steps, "must exceed policy.vq_steps"),
                              ("final_lr_fraction", 0.1, "final_lr_fraction")):
        bad = c.train.copy_and_resolve_references()
        setattr(bad, key, value)
        with pytest.raises(ValueError, match=match):
            policy.optimizer(bad)
