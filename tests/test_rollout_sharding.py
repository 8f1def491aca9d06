"""The fused rollout's contract: it equals a host loop, and sharding its episodes (or the
trainer's batch) over 8 virtual CPU devices changes no number. The policy is a tiny Diffusion
Policy with random weights (the contract needs no trained one, and a small U-Net compiles fast),
so this file trains nothing and pytest-xdist can run it beside the script tests."""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def tiny_pusht_policy(env):
    """-> (policy, params): a 2-level U-Net of 16/32 channels, DDIM 2, random weights, its
    normaliser fitted to Push-T-sized random data (state obs [5], actions [2] in pixels)."""
    from aloha_jax import policies
    from aloha_jax.data import dataset, normalize

    cfg = policies.default_config("diffusion")
    cfg.update(dict(down_dims=(16, 32), step_embed_dim=16, groups=4, num_inference_steps=2))
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 512, (32, 5)).astype(np.float32)
    action = rng.uniform(0, 512, (32, env.action_size)).astype(np.float32)
    policy = policies.make(cfg, normalize.fit(obs, action, cfg.norm_mode), env.action_size)
    batch = dataset.from_arrays(obs, action, np.asarray([32]), policy.obs_horizon, policy.horizon).gather(jnp.arange(2))
    return policy, jax.jit(policy.init)(jax.random.PRNGKey(0), batch)  # one compile, not one per op


STEPS, EPISODES = 10, 8  # 8 episodes: one per device of the sharded check, on the same program


@pytest.fixture(scope="module")
def open_loop_rollout():
    """The tiny policy's fused rollout of STEPS steps for open loop's static form (its action
    horizon traced), compiled once for this file's tests: -> (env, reset, step, policy, params,
    fn, sample)."""
    from aloha_jax import decoding
    from aloha_jax.eval import rollout
    from conftest import jitted

    env, reset, step = jitted("pusht")  # Push-T, state: compiled once per session
    policy, params = tiny_pusht_policy(env)
    form = decoding.make("open_loop", policy).static_form()
    fn = jax.jit(rollout.make_rollout(env, policy, form, rollout.RolloutSpec(num_steps=STEPS, record=True)))
    return env, reset, step, policy, params, fn, jax.jit(policy.sample_chunk, static_argnums=3)


def test_fused_rollout_equals_a_step_by_step_python_loop(open_loop_rollout):
    """The one-jit rollout against a host loop: jitted policy call per replan, env.step per step."""
    from aloha_jax import decoding
    from aloha_jax.eval import rollout
    from aloha_jax.eval import episode_keys

    env, reset, step, policy, params, fn, sample = open_loop_rollout
    dec = decoding.make("open_loop", policy)
    steps, keys, horizon = STEPS, episode_keys(1, EPISODES), dec.traced()
    fused = jax.device_get(fn(params, keys, 0.0, None, None, horizon))
    again = jax.device_get(fn(params, keys, 0.0, None, None, horizon))
    for k in fused:  # a function of the keys
        np.testing.assert_array_equal(fused[k], again[k])
    assert fused["action"].shape == (EPISODES, steps, 2) and fused["state"].shape == (EPISODES, steps, 5)
    assert fused["success"].shape == (EPISODES,) and fused["max_coverage"].shape == (EPISODES,)
    host_loop(env, reset, step, policy, params, dec, sample, keys[:2], steps, fused)  # two suffice
    # Episodes started from given initial states (evaluate --init_from): the host loop with reset_to.
    init = jnp.asarray([[100.0, 400.0, 250.0, 260.0, 0.5], [300.0, 120.0, 200.0, 300.0, -1.0]] * (EPISODES // 2))
    given = jax.device_get(fn(params, keys, 0.0, None, init, horizon))
    assert not np.allclose(given["state"], fused["state"])
    host_loop(env, jax.jit(env.reset_to), step, policy, params, dec, sample, keys[:2], steps, given, init)
    # A finished episode stops changing: the rollout's per-episode select keeps a done state.
    s0 = reset(keys[0])
    pair = jax.tree.map(lambda x: jnp.stack([x, x]), s0)
    pair = pair.replace(done=jnp.array([1.0, 0.0]))
    new = jax.tree.map(lambda x: jnp.stack([x, x]), step(s0, jnp.array([400.0, 400.0])))
    frozen = rollout._where(pair.done < 0.5, new, pair)
    np.testing.assert_array_equal(np.asarray(frozen.data.qpos[0]), np.asarray(s0.data.qpos))
    assert not np.array_equal(np.asarray(frozen.data.qpos[1]), np.asarray(s0.data.qpos))


def test_open_loop_horizons_share_one_compiled_rollout(open_loop_rollout):
    """Open loop at any action horizon (and frozenK, closed loop) runs on one compiled rollout
    with K traced, and each K still matches a host loop that replans every K steps."""
    from aloha_jax import decoding
    from aloha_jax import eval as evaluate
    from aloha_jax.eval import episode_keys

    env, reset, step, policy, params, fn, sample = open_loop_rollout
    steps, keys = STEPS, episode_keys(3, EPISODES)
    ol3, ol2 = decoding.make("open_loop@3", policy), decoding.make("open_loop@2", policy)
    # The fixture's rollout may already hold programs of the other test (its init=None one,
    # which these calls share, and its init=array one): count only what these calls add.
    sizes = [fn._cache_size()]
    for dec in (ol3, ol2):
        out = jax.device_get(fn(params, keys, 0.0, None, None, dec.traced()))
        host_loop(env, reset, step, policy, params, dec, sample, keys[:2], steps, out)
        np.testing.assert_array_equal(out["chunk_size"], dec.action_horizon)
        sizes.append(fn._cache_size())
    assert sizes[2] == sizes[1] <= sizes[0] + 1  # at most one program for both horizons
    ev = evaluate.Evaluator(env, policy, ol3, evaluate.RolloutSpec(num_steps=steps), batch_size=EPISODES)
    assert ev.serves(decoding.make("frozen@5", policy)) and ev.serves(decoding.make("closed_loop", policy))
    assert not ev.serves(decoding.make("ema", policy))
    with pytest.raises(ValueError, match="exceeds"):
        ev.episodes(params, keys, decoder=decoding.make(f"open_loop@{policy.chunk_size + 1}", policy))
    with pytest.raises(ValueError, match="compiled for"):
        ev.episodes(params, keys, decoder=decoding.make("ema", policy))


def test_progress_from_inside_the_rollout_changes_no_number(open_loop_rollout):
    """An Evaluator reporting progress every 3 steps (jax.debug.callback inside the scan) hears
    counts from inside the batch, and its episodes equal the silent rollout's (same batch shape)."""
    from aloha_jax import decoding
    from aloha_jax import eval as evaluate
    from aloha_jax.eval import episode_keys

    env, reset, step, policy, params, fn, sample = open_loop_rollout
    dec, keys = decoding.make("open_loop", policy), episode_keys(5, EPISODES)
    heard = []
    ev = evaluate.Evaluator(env, policy, dec, evaluate.RolloutSpec(num_steps=STEPS, every=3, record=True), batch_size=EPISODES)
    out, _ = ev.episodes(params, keys, progress=heard.append)
    assert sorted(set(heard)) == [3 * EPISODES, 6 * EPISODES, 9 * EPISODES, STEPS * EPISODES]  # episode-steps
    silent = jax.device_get(fn(params, keys, 0.0, None, None, dec.traced()))
    for k in ("action", "state", "success", "max_reward"):
        np.testing.assert_array_equal(out[k], silent[k], err_msg=k)


def host_loop(env, reset, step, policy, params, dec, sample, keys, steps, fused, init=None):
    """Steps each episode on the host (reset(k) or reset(k, init[e])) and checks the fused
    rollout's recorded actions and states against it."""
    for e in range(keys.shape[0]):
        k_reset, _, _, k_loop = (jax.random.fold_in(keys[e], i) for i in range(4))
        state = reset(k_reset) if init is None else reset(k_reset, init[e])
        hist = jax.tree.map(lambda o: jnp.repeat(o[None], policy.obs_horizon, 0), state.obs)
        chunk, i = None, 0
        for t in range(steps):
            if t % dec.replan_every == 0:
                chunk, i = sample(params, hist, jax.random.fold_in(k_loop, t), 1)[0], 0
            action = chunk[i]
            i += 1
            if state.done < 0.5:
                state = step(state, action)
            hist = jax.tree.map(lambda h, o: jnp.concatenate([h[1:], o[None]]), hist, state.obs)
            np.testing.assert_allclose(np.asarray(action), fused["action"][e, t], rtol=1e-4, atol=1e-3)
            np.testing.assert_allclose(np.asarray(env.state_vector(state.data)), fused["state"][e, t],
                                       rtol=1e-4, atol=1e-3)


SHARDED = r"""
import sys
from aloha_jax.utils import xla
xla.configure()
import jax, numpy as np
assert len(jax.devices()) == 8, jax.devices()
import envs
from aloha_jax import decoding
from aloha_jax.eval import RolloutSpec, episode_keys, make_rollout
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from tests.test_policies_train import _tiny_trainer
from tests.test_rollout_sharding import EPISODES, STEPS, tiny_pusht_policy
out = {}
# the trainer: params replicated, the batch of 16 sharded over the 8 devices
trainer, _ = _tiny_trainer(batch_size=16)
state = trainer.init_state()
for _ in range(3):
    state, m = trainer.update(state)
assert len(state.params["params"]["unet"]["Conv_0"]["kernel"].sharding.device_set) == 8
out.update({f"param{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(state.params))}, loss=float(m["loss"]))
# the fused rollout: the episode keys sharded over the 8 devices
env = envs.load("pusht")
policy, params = tiny_pusht_policy(env)
dec = decoding.make("open_loop", policy)
fn = jax.jit(make_rollout(env, policy, dec.static_form(), RolloutSpec(num_steps=STEPS, record=True)))
keys = jax.device_put(episode_keys(1, EPISODES), NamedSharding(Mesh(np.asarray(jax.devices()), ("batch",)), P("batch")))
res = fn(params, keys, 0.0, None, None, dec.traced())
assert len(res["action"].sharding.device_set) == 8
out.update({f"rollout_{k}": np.asarray(v) for k, v in res.items()})
np.savez(sys.argv[1], **out)
"""


@pytest.fixture(scope="module")
def sharded(tmp_path_factory):
    """The trainer's update and the fused rollout, run in one subprocess with 8 virtual CPU
    devices (the device count is fixed when JAX starts) -> their results, to set beside the
    same computations on this process's one device."""
    path = str(tmp_path_factory.mktemp("sharded") / "out.npz")
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=8", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", SHARDED, path], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return dict(np.load(path))


def test_sharded_step_equals_single_device_step(sharded):
    """Params replicated, batch sharded over 8 devices: the same update as on one device."""
    from tests.test_policies_train import _tiny_trainer

    trainer, _ = _tiny_trainer(batch_size=16)
    state = trainer.init_state()
    for _ in range(3):
        state, m = trainer.update(state)
    for i, a in enumerate(jax.tree.leaves(state.params)):
        np.testing.assert_allclose(np.asarray(a), sharded[f"param{i}"], rtol=2e-4, atol=2e-5)
    assert abs(float(m["loss"]) - float(sharded["loss"])) < 1e-4 * max(1, abs(float(m["loss"])))


def test_sharded_rollout_equals_unsharded(sharded, open_loop_rollout):
    from aloha_jax import decoding
    from aloha_jax.eval import episode_keys

    _, _, _, policy, params, fn, _ = open_loop_rollout
    out = jax.device_get(fn(params, episode_keys(1, EPISODES), 0.0, None, None,
                            decoding.make("open_loop", policy).traced()))
    for k, v in out.items():
        np.testing.assert_allclose(v, sharded[f"rollout_{k}"], rtol=1e-4, atol=1e-4)


def test_summary_counts_success_within_a_shorter_limit():
    from aloha_jax.eval import report

    result = {"success": np.array([1.0, 1.0, 1.0, 0.0]), "nan": np.zeros(4), "steps_to_success": np.array([120, 300, 301, 400]),
              "max_reward": np.array([4.0, 4.0, 4.0, 2.0])}
    s = report.summarize(result, within=(300, 100))
    assert s["success_rate"] == 0.75 and s["success_within_300"] == 0.5 and s["success_within_100"] == 0.0
    lo, hi = s["success_within_300_ci95"]
    assert lo < 0.5 < hi
    assert "success_within_300" not in report.summarize(result)
    # completion time of the successful episodes at the control period (ALOHA: 0.02 s)
    timed = report.summarize(result, dt=0.02)
    np.testing.assert_allclose([timed["mean_time_s"], timed["std_time_s"]], [np.mean([2.4, 6.0, 6.02]), np.std([2.4, 6.0, 6.02])])
    assert "mean_time_s" not in s



def test_stacked_weak_candidates_equal_two_sampler_calls(open_loop_rollout):
    """BID with the strong and weak parameter sets stacked into one sampler call chooses the
    same chunks as with two calls (the same draws), and refuses a weak policy that computes
    differently."""
    from aloha_jax import decoding, policies
    from aloha_jax.eval import rollout

    env, _, _, policy, params, _, _ = open_loop_rollout
    weak_params = jax.tree.map(lambda p: 0.5 * p, params)  # a different network, the same structure
    dec = decoding.make("bid:num_samples=6:num_mode=3", policy)
    rng = np.random.default_rng(0)
    hist = jnp.asarray(rng.uniform(0, 512, (EPISODES, policy.obs_horizon, 5)), jnp.float32)
    state = jax.vmap(lambda _: dec.init(env.action_size, policy.chunk_size))(jnp.arange(EPISODES))
    keys = jax.random.split(jax.random.PRNGKey(3), EPISODES)
    chosen = {}
    for stack in (False, True):
        plan = jax.jit(rollout.make_planner(policy, dec, policy, stack))
        first = plan(params, weak_params, state, hist, keys)  # no previous chunk: forward contrast alone
        later = plan(params, weak_params, first, hist + 3.0, jax.random.split(jax.random.PRNGKey(4), EPISODES))
        chosen[stack] = np.asarray(first["chunk"]), np.asarray(later["chunk"])
    for a, b in zip(chosen[True], chosen[False]):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-3)
    assert np.abs(chosen[False][1]).max() > 1.0  # actions in pixels, not a degenerate zero chunk
    cfg = policy.config.copy_and_resolve_references()
    cfg.num_inference_steps = 3
    other = policies.make(cfg, policy.normalizer, env.action_size)
    with pytest.raises(ValueError, match="stack_weak needs a weak policy"):
        rollout.make_rollout(env, policy, dec, rollout.RolloutSpec(num_steps=STEPS, weak_policy=other, stack_weak=True))
