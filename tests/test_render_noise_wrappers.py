import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import jitted
from envs.noise import ActionNoise, ChunkNoise, make_action_noise


@pytest.mark.parametrize("init", [[100, 100, 300, 300, 0.5], [400, 200, 200, 350, 2.0]])
def test_pixels_match_gym_pusht_render(init):
    import warnings

    warnings.filterwarnings("ignore")
    import gym_pusht  # noqa: F401
    import gymnasium as gym

    ref_env = gym.make("gym_pusht/PushT-v0", obs_type="pixels")
    ref, _ = ref_env.reset(options={"reset_to_state": np.asarray(init, np.float64)})
    env, _, _ = jitted("pusht", obs_type="pixels")
    ours = np.asarray(jax.jit(env.reset_to)(jax.random.PRNGKey(0), jnp.asarray(init, jnp.float32)).obs)
    assert ours.shape == ref.shape == (96, 96, 3) and ours.dtype == np.uint8
    diff = np.abs(ours.astype(float) - ref.astype(float))
    assert diff.mean() < 3.0  # out of 255: edges differ by anti-aliasing only
    assert np.mean(diff.max(-1) < 40) > 0.98


def test_pixels_render_batched_and_show_agent():
    env, _, _ = jitted("pusht", obs_type="pixels_agent_pos")
    inits = jnp.asarray([[100, 100, 300, 300, 0.5], [400, 420, 200, 150, 2.0]], jnp.float32)
    states = jax.jit(jax.vmap(env.reset_to))(jax.random.split(jax.random.PRNGKey(0), 2), inits)
    img = np.asarray(states.obs["pixels"])
    assert img.shape == (2, 96, 96, 3)
    for b, (ax, ay) in enumerate(np.asarray(states.obs["agent_pos"])):
        r, c = int(ay / 512 * 96), int(ax / 512 * 96)
        assert img[b, r, c, 2] > 200 and img[b, r, c, 0] < 120  # blue agent disc (rows = y)


def test_action_noise_level_zero_is_identity_and_formula_holds():
    noise = ActionNoise()
    ns = noise.init(jax.random.PRNGKey(0), 2)
    actions = jnp.asarray(np.random.default_rng(0).uniform(0, 512, (12, 2)), jnp.float32)
    apply = jax.jit(noise.apply)
    out0, out1, factors = [], [], []
    ns0 = ns1 = ns
    replans = [t % 4 == 0 for t in range(12)]  # an open-loop decoder replanning every 4 steps
    for a, r in zip(actions, replans):
        e0, ns0 = apply(ns0, a, 0.0, r)
        e1, ns1 = apply(ns1, a, 1.5, r)
        out0.append(e0), out1.append(e1), factors.append(ns1.factor)
    np.testing.assert_array_equal(np.array(out0), np.asarray(actions))
    factors = np.array(factors)
    assert np.all((np.abs(factors) >= 0.5) & (np.abs(factors) <= 1.5))
    # Redrawn every 5 steps, constant in between.
    for t in range(12):
        same = np.array_equal(factors[t], factors[t - 1]) if t else True
        assert same == (t % 5 != 0 or t == 0)
    # executed_t = a_t + level * sum_{p<=s<=t} factor_s * (a_s - a_{s-1}), p = the last replan
    # (BID's noise_cum over the current chunk): the drift restarts with every new chunk.
    steps = np.concatenate([np.zeros((1, 2)), factors[1:] * np.diff(np.asarray(actions), axis=0)])
    expected = np.zeros_like(steps)
    for t in range(12):
        expected[t] = steps[t] + (0 if replans[t] else expected[t - 1])
    np.testing.assert_allclose(np.array(out1), np.asarray(actions) + 1.5 * expected, rtol=1e-5, atol=1e-3)
    assert not np.allclose(expected[4], expected[3] + steps[4])  # it did restart at step 4


@pytest.mark.parametrize("start", [0, 1])
def test_chunk_noise_matches_the_reference_noise_generator(start):
    """ChunkNoise against the BID reference's NoiseGenerator.step on its `action_pred` (the whole
    prediction, `start` past steps first): per plan, fresh = factor * diff(prediction) with one
    factor per dimension, |factor| in [0.5, 1.5]; blended 0.9 old + 0.1 fresh after the first
    plan; cumsum along the prediction; the j-th action executed from the plan gets
    level * cumsum[j] (with a past step the first difference is a_t - a_{t-1}; without one the
    first is a_{t+1} - a_t). Each plan's factor is recovered from its first action and must then
    predict the plan's later actions."""
    h, a, level = 6, 2, 1.5
    noise = ChunkNoise()
    ns = noise.init(jax.random.PRNGKey(3), a, h)
    apply = jax.jit(noise.apply)
    chunks = np.random.default_rng(0).uniform(0, 512, (3, h, a)).astype(np.float32)
    # plan 0 at t=0, executed 3 steps (open loop @3), plan 1 for 3 steps, plan 2 for 1
    schedule = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 0)]
    prev, factors = None, []
    for c, j in schedule:
        i = start + j
        view = (jnp.asarray(chunks[c]), jnp.int32(i), jnp.int32(start))
        action = jnp.asarray(chunks[c, i])
        e0, _ = apply(ns, action, 0.0, j == 0, plan=view)
        np.testing.assert_array_equal(np.asarray(e0), chunks[c, i])  # level 0: untouched
        e, ns = apply(ns, action, level, j == 0, plan=view)
        off = (np.asarray(e) - chunks[c, i]) / level
        d = np.diff(chunks[c], axis=0)
        if j == 0:
            f = off / d[0] if prev is None else (off - 0.9 * prev[0]) / (0.1 * d[0])
            factors.append(f)
            prev = f * d if prev is None else 0.9 * prev + 0.1 * f * d
        np.testing.assert_allclose(off, np.cumsum(prev, axis=0)[j], rtol=1e-3, atol=1e-2)
    assert all(np.all((np.abs(f) >= 0.5 - 1e-3) & (np.abs(f) <= 1.5 + 1e-3)) for f in factors)
    assert not np.allclose(factors[0], factors[1])  # redrawn on each plan
    # positions past the last difference reuse it; no plan view is a clear error
    view = (jnp.asarray(chunks[2]), jnp.int32(h - 1), jnp.int32(0))
    e_last, _ = ChunkNoise().apply(ns, jnp.zeros(a), 1.0, False, plan=view)
    np.testing.assert_allclose(np.asarray(e_last), np.cumsum(prev, axis=0)[-1], rtol=1e-3, atol=1e-2)
    with pytest.raises(ValueError, match="plan"):
        noise.apply(ns, jnp.zeros(a), 1.0, True)
    with pytest.raises(ValueError, match="valid: \\['chunk', 'step'\\]"):
        make_action_noise("gauss")


def test_chunk_noise_on_a_one_action_chunk_adds_nothing():
    """A policy predicting one action (ACT with chunk 1) has no differences to draw noise from."""
    noise = ChunkNoise()
    state = noise.init(jax.random.PRNGKey(0), 3, 1)
    action = jnp.array([0.1, -0.2, 0.3])
    for replanned in (True, True, False):
        out, state = noise.apply(state, action, 1.5, replanned, (action[None], jnp.int32(0), jnp.int32(0)))
        np.testing.assert_array_equal(np.asarray(out), np.asarray(action))
    with pytest.raises(ValueError, match="chunk size"):
        noise.init(jax.random.PRNGKey(0), 3, 0)


def test_brax_training_wrappers_take_the_env_as_it_is(pusht):
    """brax's episode length, auto-reset and vmap (`brax.envs.wrappers.training.wrap`, what its
    agents train through) run on our State: done and truncation at the limit, and the step that
    ends an episode returns the first observation again."""
    from brax.envs.wrappers import training

    env, _, _ = pusht
    wrapped = training.wrap(env, episode_length=3)
    reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
    state = reset(jax.random.split(jax.random.PRNGKey(0), 2))
    first_obs = np.asarray(state.obs)
    assert first_obs.shape == (2, 5) and wrapped.action_size == 2
    dones = []
    for _ in range(3):
        state = step(state, jnp.full((2, 2), 256.0))
        dones.append(np.asarray(state.done))
    assert np.all(dones[0] == 0) and np.all(dones[-1] == 1) and np.all(np.asarray(state.info["truncation"]) == 1)
    np.testing.assert_allclose(np.asarray(state.obs), first_obs)
    assert state.replace(pipeline_state=None).data is None  # brax's field name replaces ours
