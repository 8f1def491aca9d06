"""Decoders as pure state machines, checked against hand-computed cases."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aloha_jax import decoding


def fixed_sampler(chunks):
    """sample_fn returning the next of a fixed list of chunks [T, H, A] at each call (by step)."""
    chunks = jnp.asarray(chunks, jnp.float32)

    def at(t):
        return lambda rng, n, **kw: jnp.repeat(chunks[t][None], n, axis=0)
    return at


def test_open_loop_executes_chunks_in_order_and_replans():
    dec = decoding.OpenLoop(action_horizon=2)
    chunks = np.arange(5 * 3).reshape(5, 3, 1).astype(np.float32)  # chunk t: [3t, 3t+1, 3t+2]
    at = fixed_sampler(chunks)
    s = dec.init(1, 3)
    out = []
    for t in range(6):
        if bool(dec.needs_plan(s, jnp.asarray(t))):
            s = dec.plan(s, at(t), jax.random.PRNGKey(t))
        a, s = dec.act(s)
        out.append(float(a[0]))
    assert out == [0, 1, 6, 7, 12, 13]  # chunks planned at t = 0, 2, 4, two actions each
    with pytest.raises(ValueError, match="exceeds"):
        decoding.OpenLoop(4).init(1, 3)


def test_temporal_ensemble_weights_the_oldest_most():
    m = 0.5
    dec = decoding.TemporalEnsemble(m=m)
    # Chunk planned at t predicts value 10*t + i for step t + i.
    chunks = np.array([[[10 * t + i] for i in range(3)] for t in range(4)], np.float32)
    at = fixed_sampler(chunks)
    s = dec.init(1, 3)
    acts = []
    for t in range(4):
        s = dec.plan(s, at(t), jax.random.PRNGKey(0))
        a, s = dec.act(s)
        acts.append(float(a[0]))
    # Step 2: predictions from chunks 0, 1, 2 are 2, 11, 20 (oldest first), weights exp(-m i).
    w = np.exp(-m * np.arange(3))
    assert acts[2] == pytest.approx(float(np.dot(w, [2, 11, 20]) / w.sum()), rel=1e-5)
    assert acts[0] == pytest.approx(0.0)
    # Step 3: only the three newest chunks (planned at 1, 2, 3) still cover it.
    assert acts[3] == pytest.approx(float(np.dot(w, [12, 21, 30]) / w.sum()), rel=1e-5)
    # noise_scale reaches the sampler only when set (ACT's sample_chunk takes no such argument).
    seen = []
    record = lambda rng, n, **kw: seen.append(kw) or jnp.zeros((n, 3, 1))
    decoding.TemporalEnsemble().plan(dec.init(1, 3), record, jax.random.PRNGKey(0))
    decoding.TemporalEnsemble(noise_scale=0.0).plan(dec.init(1, 3), record, jax.random.PRNGKey(0))
    assert seen == [{}, {"noise_scale": 0.0}]


def test_ema_blends_the_overlap_recursively():
    dec = decoding.EMA(beta=0.25, action_horizon=1)
    ones, twos = np.ones((2, 3, 1)), 2 * np.ones((2, 3, 1))
    s = dec.init(1, 3)
    s = dec.plan(s, fixed_sampler(ones)(0), jax.random.PRNGKey(0))
    a, s = dec.act(s)
    assert float(a[0]) == 1.0  # first chunk taken as is
    s = dec.plan(s, fixed_sampler(twos)(0), jax.random.PRNGKey(0))
    a, s = dec.act(s)
    assert float(a[0]) == pytest.approx(0.25 * 1 + 0.75 * 2)


def _bid_reference(strong, weak, prior, n_keep, rho, ah):
    """The spec, written with loops: backward-coherence filter, then forward contrast."""
    h = strong.shape[1]
    ov = h - ah
    w = rho ** np.arange(ov)
    w = w / w.sum()
    back = lambda c: float(sum(w[i] * np.linalg.norm(c[i] - prior[i]) for i in range(ov)))
    dist = lambda a, b: float(np.mean([np.linalg.norm(a[i] - b[i]) for i in range(h)]))
    s_keep = sorted(range(len(strong)), key=lambda j: back(strong[j]))[:n_keep]
    w_keep = sorted(range(len(weak)), key=lambda j: back(weak[j]))[:n_keep]
    half = n_keep // 2
    best, best_score = None, np.inf
    for j in s_keep:
        pos = sorted(dist(strong[j], strong[o]) for o in s_keep if o != j)[:half]
        neg = sorted(dist(strong[j], weak[o]) for o in w_keep)[:half]
        score = back(strong[j]) + np.mean(pos) - np.mean(neg)
        if score < best_score:
            best, best_score = j, score
    return best


def test_bid_matches_a_loop_reference_and_rejects_incoherent_candidates():
    dec = decoding.BID(num_samples=15, num_mode=3, rho=0.5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        strong = rng.normal(size=(15, 8, 2)).astype(np.float32)
        weak = rng.normal(size=(15, 8, 2)).astype(np.float32)
        prior = rng.normal(size=(8, 2)).astype(np.float32)
        idx, _ = jax.jit(dec.select)(strong, weak, prior, jnp.asarray(True))
        assert int(idx) == _bid_reference(strong, weak, prior, 5, 0.5, 1)
    # A candidate far from the previous chunk never wins, however typical it is otherwise.
    strong = np.zeros((15, 8, 1), np.float32)
    strong[:3] += np.linspace(0.0, 0.2, 3)[:, None, None]  # near the prior (0)
    strong[3:] += 5.0 + 0.01 * np.arange(12)[:, None, None]  # a tight, incoherent cluster
    idx, _ = dec.select(strong, None, np.zeros((8, 1), np.float32), jnp.asarray(True))
    assert int(idx) < 3
    # Batched over episodes: a vmapped argmin under jit.
    batched = jax.jit(jax.vmap(lambda s: dec.select(s, None, jnp.zeros((8, 1)), jnp.asarray(True))[0]))
    np.testing.assert_array_equal(np.asarray(batched(jnp.stack([strong, strong]))), [idx, idx])
    with pytest.raises(ValueError, match="survivors"):
        decoding.BID(num_samples=3, num_mode=3)


def test_make_checks_names_arguments_and_policy_kind():
    class FakeACT:
        action_horizon = 5
    assert decoding.make("open_loop", FakeACT()).replan_every == 5
    assert decoding.make("closed_loop", FakeACT()).replan_every == 1
    with pytest.raises(ValueError, match="unknown decoder"):
        decoding.make("beam", FakeACT())
    with pytest.raises(ValueError, match="unknown argument"):
        decoding.make("bid", FakeACT(), N=3)
    with pytest.raises(ValueError, match="needs a diffusion policy"):
        decoding.make("warmstart", FakeACT())
    with pytest.raises(ValueError, match="noise_scale needs a diffusion policy"):
        decoding.make("temporal_ensemble", FakeACT(), noise_scale=0.0)
    assert decoding.make("temporal_ensemble", FakeACT()).noise_scale == 1.0
    # `:key=value` suffixes: the sweep's way to pass arguments
    bid = decoding.make("bid:rho=0.9:num_samples=8", FakeACT())
    assert (bid.rho, bid.num_samples, bid.num_mode) == (0.9, 8, 3)
    # `defaults` (the sweep's --bid_samples) sits under the suffixes, and other decoders ignore it
    assert decoding.make("bid", FakeACT(), defaults={"num_samples": 6}).num_samples == 6
    assert decoding.make("bid:num_samples=8", FakeACT(), defaults={"num_samples": 6}).num_samples == 8
    assert decoding.make("closed_loop", FakeACT(), defaults={"num_samples": 6}).replan_every == 1
    with pytest.raises(ValueError, match="given twice"):
        decoding.make("open_loop@2:action_horizon=3", FakeACT())
    with pytest.raises(ValueError, match="noise_scale needs a diffusion policy"):
        decoding.make("temporal_ensemble:noise_scale=0", FakeACT())
    for bad, msg in [("bid:rho", "key=value"), ("bid:rho=high", "bad value 'high'"), ("bid:rho=1:rho=2", "each key once"),
                     ("bid:beta=0.5", "unknown config key 'beta'")]:
        with pytest.raises(ValueError, match=msg):
            decoding.make(bad, FakeACT())
