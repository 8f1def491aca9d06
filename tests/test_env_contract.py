"""The environment contract, over every registered task and observation type."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from conftest import jitted

CASES = [(name, {}) for name in envs.ALL_ENVS] + [
    ("pusht", {"obs_type": t}) for t in ("keypoints", "pixels", "pixels_agent_pos")
]


def _ids(case):
    name, kw = case
    return name + "".join(f"-{v}" for v in kw.values())


def _random_action(env, rng):
    if hasattr(env.unwrapped, "action_low"):
        return jax.random.uniform(rng, (env.action_size,), minval=env.action_low, maxval=env.action_high)
    return jax.random.uniform(rng, (env.action_size,), minval=50.0, maxval=460.0)


@pytest.mark.parametrize("case", CASES, ids=_ids)
def test_contract(case):
    name, kw = case
    env, reset, step = jitted(name, **kw)
    assert env.mj_model is not None and env.dt > 0 and env.action_size > 0

    state = reset(jax.random.PRNGKey(0))
    sizes = env.observation_size
    obs_shapes = jax.tree.map(lambda x: x.shape[0] if x.ndim == 1 else tuple(x.shape), state.obs)
    assert obs_shapes == sizes

    # Pure: stepping leaves the input state's values untouched.
    before = jax.tree.map(np.array, state)
    rng = jax.random.PRNGKey(1)
    for _ in range(3):
        rng, k = jax.random.split(rng)
        new = step(state, _random_action(env, k))
        jax.tree.map(np.testing.assert_array_equal, before, jax.tree.map(np.array, state))
        state, before = new, jax.tree.map(np.array, new)
        for leaf in jax.tree.leaves((state.obs, state.reward, state.done, state.metrics)):
            assert np.all(np.isfinite(np.asarray(leaf, np.float64)))
        assert state.reward.shape == () and state.done.shape == ()
        assert set(state.metrics) >= {"success", "nan"}

    # Deterministic for a seed; different for another seed.
    a = jax.tree.map(np.asarray, reset(jax.random.PRNGKey(7)).obs)
    b = jax.tree.map(np.asarray, reset(jax.random.PRNGKey(7)).obs)
    c = jax.tree.map(np.asarray, reset(jax.random.PRNGKey(8)).obs)
    jax.tree.map(np.testing.assert_array_equal, a, b)
    assert any(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(c)))


def test_vmapped_batch_matches_single(pusht, pusht_vmapped):
    env, reset, step = pusht
    vreset, vstep = pusht_vmapped
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    actions = jnp.array([[100.0, 100.0], [300.0, 200.0], [256.0, 256.0], [400.0, 50.0]])
    batch = vstep(vreset(keys), actions)
    for i in range(4):
        single = step(reset(keys[i]), actions[i])
        np.testing.assert_allclose(batch.obs[i], single.obs, rtol=1e-5, atol=1e-3)


def test_nan_ends_one_episode_and_the_batch_goes_on(pusht_vmapped):
    vreset, vstep = pusht_vmapped
    states = vreset(jax.random.split(jax.random.PRNGKey(0), 4))
    actions = jnp.asarray([[200.0, 200.0], [jnp.nan, 100.0], [300.0, 300.0], [256.0, 256.0]])
    for _ in range(2):
        states = vstep(states, actions)
    np.testing.assert_array_equal(np.asarray(states.metrics["nan"]), [0, 1, 0, 0])
    assert np.asarray(states.done)[1] == 1 and np.asarray(states.metrics["success"])[1] == 0
    assert np.all(np.isfinite(np.asarray(states.obs)))
    assert np.all(np.isfinite(np.asarray(states.data.qpos)))
