"""The policy protocol (`aloha_jax.policies.base.Policy`), checked on every registered policy alike:
init, loss, one optimiser update with the policy's own hooks, `sample_chunk` with each keyword it
declares and the one refusal of those it does not, every decoder it supports planning and acting
on it (traced) or refused as its capabilities say, and a run folder written and loaded back."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
import pytest

from aloha_jax import decoding, policies, runs, train
from aloha_jax.data import dataset, normalize
from aloha_jax.eval import RolloutSpec, episode_keys, make_rollout

SIZES = (2, 4, 6, 8)
TINY = {  # Push-T-sized (state [5], action [2]) and small enough to trace in a second
    "act": dict(d_model=32, heads=2, ff_dim=64, enc_layers=1, dec_layers=1, cvae_layers=1, latent_dim=4, horizon=8,
                action_horizon=4, dropout=0.0, attention_dropout=0.0),
    "adaptive": dict(horizon=8, action_horizon=8, chunk_sizes=SIZES, embed_dim=32, state_hidden=(32,),
                     action_head=(32,), chunk_head=(32,)),
    "diffusion": dict(obs_horizon=2, horizon=8, action_horizon=4, down_dims=(16, 32), step_embed_dim=16, groups=4,
                      sampler="ddim", num_inference_steps=2),
    "vqbet": dict(gpt_layers=1, gpt_heads=2, gpt_width=32, gpt_output_dim=32, vq_dim=16, vq_hidden=(32, 32),
                  vq_steps=4, gpt_dropout=0.0),
}
# decoders that need an ALOHA task's stage metric; the rest are tried on Push-T
NEEDS_STAGES = ("stage_schedule",)


def test_every_registered_policy_is_covered():
    assert sorted(TINY) == sorted(policies.NAMES)


def _config(name):
    from experiments.configs import common

    config = common.base("pusht", "state", "", name)
    config.policy.update(TINY[name])
    return config


def _setup(name):
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 512, (64, 5)).astype(np.float32)
    action = (256 + np.cumsum(rng.normal(0, 10, (64, 2)), 0)).astype(np.float32)
    config = _config(name)
    norm = normalize.fit(obs, action, config.policy.norm_mode)
    policy = policies.make(config.policy, norm, 2)
    label = (obs[:, 0] > 256).astype(np.int32)
    data = dataset.from_arrays(obs, action, np.asarray([32, 64]), policy.obs_horizon, policy.horizon,
                               chunk_label=label)
    batch = data.gather(jnp.arange(4))
    return config, policy, batch


@pytest.fixture(scope="module", params=sorted(TINY))
def setup(request):
    config, policy, batch = _setup(request.param)
    params = jax.jit(policy.init)(jax.random.PRNGKey(0), batch)
    return request.param, config, policy, batch, params


def test_init_loss_and_one_update(setup):
    _, _, policy, batch, params = setup
    tx = (policy.optimizer(train.default_config()) or (optax.adamw(1e-3), None))[0]

    @jax.jit
    def update(p):
        (loss, metrics), grads = jax.value_and_grad(lambda q: policy.loss(q, batch, jax.random.PRNGKey(1)),
                                                    has_aux=True)(p)
        updates, _ = tx.update(grads, tx.init(p), p)
        return loss, metrics, policy.after_update(p, optax.apply_updates(p, updates), batch, jnp.asarray(0))

    loss, metrics, new = update(params)
    assert loss.shape == () and np.isfinite(float(loss)) and "loss" in metrics
    assert jax.tree.structure(new) == jax.tree.structure(params)
    moved = [float(jnp.max(jnp.abs(a - b))) for a, b in zip(jax.tree.leaves(new), jax.tree.leaves(params))]
    assert max(moved) > 0 and all(np.isfinite(moved))


def _history(policy):
    return jnp.full((policy.obs_horizon, 5), 256.0)


def test_sample_chunk_honours_what_the_policy_declares_and_refuses_the_rest(setup):
    name, _, policy, _, params = setup
    h, key = _history(policy), jax.random.PRNGKey(2)
    chunk = policy.sample_chunk(params, h, key, 3)
    assert chunk.shape == (3, policy.chunk_size, 2) and bool(jnp.all(jnp.isfinite(chunk)))
    full = policy.sample_chunk(params, h, key, 3, with_past=True)
    assert full.shape == (3, policy.past_steps + policy.chunk_size, 2)
    assert (policy.past_steps > 0) == (name == "diffusion")
    spread = float(jnp.max(jnp.std(policy.sample_chunk(params, h, key, 4), axis=0)))
    assert (spread > 0) == policy.stochastic, spread
    if policy.fixed_noise:
        noise = jnp.zeros((3, policy.horizon, 2))
        np.testing.assert_array_equal(policy.sample_chunk(params, h, key, 3, init_noise=noise),
                                      policy.sample_chunk(params, h, jax.random.PRNGKey(9), 3, init_noise=noise))
        assert policy.sample_chunk(params, h, key, 1, noise_scale=0.5).shape == (1, policy.chunk_size, 2)
    else:
        for kw in ({"init_noise": jnp.zeros((3, policy.horizon, 2))}, {"noise_scale": 0.5}):
            with pytest.raises(ValueError, match="no sampler noise to set"):
                policy.sample_chunk(params, h, key, 3, **kw)
    if policy.sizes:
        chunk, k = policy.sample_chunk(params, h, key, 1, return_chunk_size=True)
        assert int(k) in policy.sizes
    else:
        with pytest.raises(ValueError, match="has no chunk-size head"):
            policy.sample_chunk(params, h, key, 1, return_chunk_size=True)


def _expected_refusal(base, policy):
    """Why `decoding.make(base, policy)` must refuse, from the declared capabilities (None: it must not)."""
    if base in decoding.DIFFUSION_ONLY and not policy.fixed_noise:
        return "needs a diffusion policy"
    if base == "adaptive" and not policy.sizes:
        return "needs a policy with a chunk-size head"
    if base.startswith("bid") and not policy.stochastic:
        return "picks among sampled candidates"
    return None


def test_each_decoder_plans_and_acts_or_is_refused_as_declared(setup):
    """Every decoder's plan (with the policy as its sampler, and as BID's weak one) and act, and
    the fused rollout (env, policy, decoder in one jit) for one, traced: the protocol is about
    fit; each policy's compiled rollouts run in its own tests (test_vqbet, test_adaptive, ...)."""
    import envs

    name, _, policy, _, params = setup
    h = _history(policy)
    tried = []
    for base in decoding.NAMES:
        if base in NEEDS_STAGES:
            continue
        why = _expected_refusal(base, policy)
        if why:
            with pytest.raises(ValueError, match=why):
                decoding.make(base, policy)
            continue
        # the frozen gate's K = 25 is longer than these tiny chunks: it runs at the whole chunk
        dec = decoding.make(f"frozen@{policy.chunk_size}" if base == "frozen" else base, policy)

        def plan_and_act(p, rng, dec=dec):
            sample = lambda r, n, **kw: policy.sample_chunk(p, h, r, n, **kw)
            state = dec.plan(dec.init(policy.action_size, policy.chunk_size), sample, rng, sample)
            return dec.act(state)[0]

        assert jax.eval_shape(plan_and_act, params, jax.random.PRNGKey(0)).shape == (2,), base
        tried.append(base)
    assert {"open_loop", "closed_loop", "ema", "temporal_ensemble"} <= set(tried)
    run = make_rollout(envs.load("pusht", obs_type="state"), policy, decoding.make("closed_loop", policy), RolloutSpec(num_steps=3))
    assert jax.eval_shape(run, params, episode_keys(0, 2))["success"].shape == (2,)


def test_a_run_folder_round_trips(setup, tmp_path):
    name, config, policy, _, params = setup
    runs.write(str(tmp_path), config, policy.normalizer)
    with ocp.CheckpointManager(str(tmp_path / runs.CHECKPOINTS)) as mgr:
        mgr.save(7, args=ocp.args.Composite(state=ocp.args.StandardSave({"ema_params": params})))
        mgr.wait_until_finished()
    loaded_config, _, loaded, loaded_params, step = runs.load(str(tmp_path))
    assert step == 7 and type(loaded) is type(policy) and loaded_config.policy.name == name
    h, key = _history(policy), jax.random.PRNGKey(3)
    np.testing.assert_array_equal(loaded.sample_chunk(loaded_params, h, key, 2), policy.sample_chunk(params, h, key, 2))
