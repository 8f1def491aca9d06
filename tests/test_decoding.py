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
    # noise_scale reaches the sampler, as every policy's sample_chunk takes it (1.0 from any).
    seen = []
    record = lambda rng, n, **kw: seen.append(kw) or jnp.zeros((n, 3, 1))
    decoding.TemporalEnsemble().plan(dec.init(1, 3), record, jax.random.PRNGKey(0))
    decoding.TemporalEnsemble(noise_scale=0.0).plan(dec.init(1, 3), record, jax.random.PRNGKey(0))
    assert seen == [{"noise_scale": 1.0}, {"noise_scale": 0.0}]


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


def _euclidean_distance(src, tar, reduction="mean"):
    """The helper both reference codebases' selections call (bid_diffusion's and bid_lerobot's
    multi.py): norms over the action dimension, then the mean over steps unless reduction="none"."""
    dist = np.linalg.norm(src - tar, axis=-1)
    return dist.mean(axis=-1) if reduction == "mean" else dist


def _released_selection(strong, weak, prior, num_sample, beta, num_mode):
    """A NumPy transcription of the reference's selection (YuejiangLIU/bid_diffusion,
    diffusion_policy/sampler/multi.py, bidirectional_sampler, after its predict_action calls),
    batch dimension B kept, torch ops written as their NumPy equivalents: strong, weak
    [B, N, PH, AD] action_pred; prior [B, CH, AD] or None -> the chosen index [B]."""
    def topk_smallest(x, k):  # torch.topk(x, k, largest=False, dim=-1).values, sorted ascending
        return np.sort(x, axis=-1)[..., :k]

    B = strong.shape[0]
    rows = np.arange(B)[:, None]
    if prior is not None:
        CH = prior.shape[1]
        num_sample = num_sample // num_mode
        weights = np.array([beta ** i for i in range(CH)])
        weights = weights / weights.sum()
        dist_strong_sum = (_euclidean_distance(strong[:, :, :CH], prior[:, None], "none") * weights).sum(axis=2)
        index = np.argsort(dist_strong_sum, axis=1, kind="stable")[:, :num_sample]
        dist_avg_prior = dist_strong_sum[rows, index]
        strong = strong[rows, index]
        if weak is not None:
            dist_weak_sum = (_euclidean_distance(weak[:, :, :CH], prior[:, None], "none") * weights).sum(axis=2)
            weak = weak[rows, np.argsort(dist_weak_sum, axis=1, kind="stable")[:, :num_sample]]
    else:
        dist_avg_prior = 0.0
        index = np.broadcast_to(np.arange(num_sample), (B, num_sample))
    dist_pos = _euclidean_distance(strong[:, None], strong[:, :, None])  # [B, i, j]
    dist_avg_pos = topk_smallest(dist_pos, num_sample // 2 + 1)[:, :, 1:].mean(axis=-1)
    dist_avg_neg = 0.0
    if weak is not None:
        dist_neg = _euclidean_distance(strong[:, None], weak[:, :, None])  # [B, weak i, strong j]
        dist_avg_neg = topk_smallest(dist_neg, num_sample // 2).mean(axis=-1)
    dist_avg = dist_avg_prior + dist_avg_pos - dist_avg_neg
    return index[np.arange(B), dist_avg.argmin(axis=-1)]


def _paper_selection(strong, weak, prior, num_sample, rho, num_mode):
    """The paper's equation, with loops, for one case: strong, weak [N, H, A], prior [CH, A] or
    None -> index. Backward over the prior's steps (rho^i weights, normalised); the
    num_sample // num_mode most coherent of each set survive (all when there is no prior);
    forward: mean distance to the candidate's nearest half of the other strong survivors minus
    the mean of its own nearest half of the weak survivors."""
    dist = lambda a, b: float(np.mean([np.linalg.norm(a[i] - b[i]) for i in range(len(a))]))
    if prior is None:
        back = lambda c: 0.0
        keep = num_sample
    else:
        w = rho ** np.arange(len(prior))
        w = w / w.sum()
        back = lambda c: float(sum(w[i] * np.linalg.norm(c[i] - prior[i]) for i in range(len(prior))))
        keep = num_sample // num_mode
    s_keep = sorted(range(len(strong)), key=lambda j: back(strong[j]))[:keep]
    w_keep = sorted(range(len(weak)), key=lambda j: back(weak[j]))[:keep]
    half = keep // 2
    scores = {j: back(strong[j]) + np.mean(sorted(dist(strong[j], strong[o]) for o in s_keep if o != j)[:half])
              - np.mean(sorted(dist(strong[j], weak[o]) for o in w_keep)[:half]) for j in s_keep}
    return min(scores, key=scores.get)


def _candidates(rng, b, n=15, h=16, a=2):
    """Realistic-looking candidates: a few modes of smooth trajectories plus per-sample noise."""
    t = np.linspace(0, 1, h)[None, None, :, None]
    mode = rng.integers(0, 3, (b, n, 1, 1))
    slope = rng.normal(size=(b, 1, 1, a)) * (1 + mode)
    return (slope * t + 0.3 * rng.normal(size=(b, n, h, a))).astype(np.float32)


@pytest.mark.parametrize("started", [True, False])
def test_bid_released_matches_a_transcription_of_the_reference(started):
    """bid_released picks the reference's index on 1000 random cases; bid (the paper's equation)
    differs from it only in the negative term's indexing, and picks another chunk often."""
    rng = np.random.default_rng(int(started))
    b, n, ah = 1000, 15, 1
    strong, weak = _candidates(rng, b), _candidates(rng, b)
    prior = _candidates(rng, b, n=1)[:, 0, ah:]  # the previous prediction advanced by ah: [B, 15, 2]
    prior_full = np.concatenate([prior, prior[:, -1:]], axis=1)  # what shift() pads it to
    args = (jnp.asarray(strong), jnp.asarray(weak), jnp.asarray(prior_full), jnp.full((b,), started))
    picks = {}
    for released in (True, False):
        dec = decoding.BID(num_samples=n, num_mode=3, rho=0.5, action_horizon=ah, released=released)
        picks[released] = np.asarray(jax.jit(jax.vmap(dec.select))(*args))
    expected = _released_selection(strong.astype(np.float64), weak.astype(np.float64),
                                   prior.astype(np.float64) if started else None, n, 0.5, 3)
    np.testing.assert_array_equal(picks[True], expected)
    paper = [_paper_selection(strong[i], weak[i], prior[i] if started else None, n, 0.5, 3) for i in range(100)]
    np.testing.assert_array_equal(picks[False][:100], paper)
    assert np.mean(picks[True] != picks[False]) > 0.2  # the indexing changes the choice


def _lerobot_selection(strong, weak, prior, num_sample=20, beta=0.90, factor=2):
    """A NumPy transcription of VQ-BeT's reference selection (Jubayer-Hamid/bid_lerobot @347306d,
    lerobot/common/samplers/multi.py, bidirectional_sampler, after its select_action calls):
    strong, weak [B, N, PH, AD] action_pred; prior [B, CH, AD] or None -> the chosen index [B]."""
    B = strong.shape[0]
    rows = np.arange(B)[:, None]
    if prior is not None:
        CH = prior.shape[1]
        num_sample = num_sample // factor
        weights = np.array([beta ** i for i in range(CH)])
        weights = weights / weights.sum()
        dist_strong_sum = (_euclidean_distance(strong[:, :, :CH], prior[:, None], "none") * weights).sum(axis=2)
        index = np.argsort(dist_strong_sum, axis=1, kind="stable")[:, :num_sample]
        strong = strong[rows, index]
        dist_weak_sum = (_euclidean_distance(weak[:, :, :CH], prior[:, None], "none") * weights).sum(axis=2)
        weak = weak[rows, np.argsort(dist_weak_sum, axis=1, kind="stable")[:, :num_sample]]
    else:
        index = np.broadcast_to(np.arange(num_sample), (B, num_sample))
    dist_pos = _euclidean_distance(strong[:, None], strong[:, :, None])
    topk = num_sample // factor
    dist_avg_pos = np.sort(dist_pos, axis=-1)[..., :topk][:, :, 1:].mean(axis=-1)
    dist_neg = _euclidean_distance(strong[:, None], weak[:, :, None])
    dist_avg_neg = np.sort(dist_neg, axis=-1)[..., :topk][:, :, 0:].mean(axis=-1)
    return index[np.arange(B), (dist_avg_pos - dist_avg_neg).argmin(axis=-1)]


@pytest.mark.parametrize("started", [True, False])
def test_bid_lerobot_matches_a_transcription_of_vqbets_reference(started):
    """bid_lerobot (VQ-BeT's chunks of 5, closed loop: the previous prediction's 4 remaining
    steps as the prior) picks the reference's index on 1000 random cases."""
    rng = np.random.default_rng(10 + int(started))
    b, n, h = 1000, 20, 5
    strong, weak = _candidates(rng, b, n=n, h=h), _candidates(rng, b, n=n, h=h)
    prior = _candidates(rng, b, n=1, h=h)[:, 0, 1:]
    prior_full = np.concatenate([prior, prior[:, -1:]], axis=1)
    class Fake:  # what the decoders read of a policy (policies.base.Policy declares it)
        action_horizon, past_steps, stochastic, fixed_noise, sizes = 5, 0, True, False, ()
    dec = decoding.make("bid_lerobot", Fake(), action_horizon=1)
    assert (dec.num_samples, dec.num_mode, dec.rho) == (20, 2, 0.9)
    picks = np.asarray(jax.jit(jax.vmap(dec.select))(jnp.asarray(strong), jnp.asarray(weak), jnp.asarray(prior_full),
                                                       jnp.full((b,), started)))
    expected = _lerobot_selection(strong.astype(np.float64), weak.astype(np.float64),
                                  prior.astype(np.float64) if started else None)
    np.testing.assert_array_equal(picks, expected)
    if started:  # Diffusion Policy's reference selection at the same N picks otherwise, often
        other = decoding.make("bid_released", Fake(), action_horizon=1, num_samples=20, num_mode=2, rho=0.9)
        assert np.mean(np.asarray(jax.vmap(other.select)(jnp.asarray(strong), jnp.asarray(weak), jnp.asarray(prior_full),
                                                         jnp.full((b,), True))) != expected) > 0.2


def test_bid_rejects_incoherent_candidates_and_reads_the_past_step():
    dec = decoding.BID(num_samples=15, num_mode=3, rho=0.5)
    # A candidate far from the previous chunk never wins, however typical it is otherwise.
    strong = np.zeros((15, 8, 1), np.float32)
    strong[:3] += np.linspace(0.0, 0.2, 3)[:, None, None]  # near the prior (0)
    strong[3:] += 5.0 + 0.01 * np.arange(12)[:, None, None]  # a tight, incoherent cluster
    idx = dec.select(strong, None, np.zeros((8, 1), np.float32), jnp.asarray(True))
    assert int(idx) < 3
    # Batched over episodes: a vmapped argmin under jit.
    batched = jax.jit(jax.vmap(lambda s: dec.select(s, None, jnp.zeros((8, 1)), jnp.asarray(True))))
    np.testing.assert_array_equal(np.asarray(batched(jnp.stack([strong, strong]))), [idx, idx])
    with pytest.raises(ValueError, match="survivors"):
        decoding.BID(num_samples=3, num_mode=3)
    # With a past step (Diffusion Policy's t-1) BID asks for whole predictions, executes from t
    # and scores the next plan against the whole previous prediction, t-1 included.
    seen = []
    def sample(rng, n, **kw):
        seen.append(kw)
        return jnp.tile(jnp.arange(4.0)[None, :, None], (n, 1, 1)) + jax.random.normal(rng, (n, 4, 1))
    past = decoding.BID(num_samples=6, num_mode=3, past=1)
    s = past.plan(past.init(1, 3), sample, jax.random.PRNGKey(0))
    assert seen == [{"with_past": True}] and s["chunk"].shape == (4, 1)
    a, _ = past.act(s)
    assert float(a[0]) == float(s["chunk"][1, 0])
    with pytest.raises(ValueError, match="exceeds"):
        decoding.BID(num_samples=6, num_mode=3, action_horizon=5).init(1, 3)
    # Executing the whole prediction leaves no prior: every plan is a first plan (forward
    # contrast over all samples), the reference's rule for its empty prior.
    whole = decoding.BID(num_samples=15, num_mode=3, action_horizon=16)
    rng = np.random.default_rng(3)
    strong, weak, prior = _candidates(rng, 20), _candidates(rng, 20), _candidates(rng, 20, n=1)[:, 0]
    for started in (True, False):
        picks = np.asarray(jax.vmap(whole.select)(strong, weak, prior, jnp.full((20,), started)))
        np.testing.assert_array_equal(picks, [_paper_selection(strong[i], weak[i], None, 15, 0.5, 3) for i in range(20)])


def test_chunk_decoders_execute_after_the_past_steps():
    class Fake:
        action_horizon, past_steps, stochastic, fixed_noise, sizes = 2, 1, True, False, ()
    dec = decoding.make("open_loop", Fake())
    assert dec.past == 1
    chunk = jnp.arange(5.0)[:, None]  # the whole prediction: [a_{t-1}, a_t, ..., a_{t+3}]
    s = dec.plan(dec.init(1, 4), lambda rng, n, with_past=False: jnp.repeat(chunk[None], n, 0), jax.random.PRNGKey(0))
    out = []
    for t in range(2):
        assert not bool(dec.needs_plan(s, jnp.asarray(t + 1))) or t == 1
        view = dec.chunk_view(s)
        a, s = dec.act(s)
        out.append((float(a[0]), int(view[1]), int(view[2])))
    assert out == [(1.0, 1, 1), (2.0, 2, 1)]
    assert bool(dec.needs_plan(s, jnp.asarray(2)))


def test_make_checks_names_arguments_and_policy_kind():
    class FakeACT:
        action_horizon, past_steps, stochastic, fixed_noise, sizes = 5, 0, True, False, ()
    assert decoding.make("open_loop", FakeACT()).replan_every == 5
    assert decoding.make("closed_loop", FakeACT()).replan_every == 1
    with pytest.raises(ValueError, match="unknown decoder"):
        decoding.make("beam", FakeACT())
    with pytest.raises(ValueError, match="unknown argument"):
        decoding.make("bid", FakeACT(), N=3)
    assert decoding.make("bid_released", FakeACT()).released and not decoding.make("bid", FakeACT()).released
    with pytest.raises(ValueError, match="unknown config key 'score_past'"):
        decoding.make("bid:score_past=false", FakeACT())
    with pytest.raises(ValueError, match="needs a diffusion policy"):
        decoding.make("warmstart", FakeACT())
    with pytest.raises(ValueError, match="noise_scale needs a diffusion policy"):
        decoding.make("temporal_ensemble", FakeACT(), noise_scale=0.0)
    assert decoding.make("temporal_ensemble", FakeACT()).noise_scale == 1.0
    # `:key=value` suffixes: the sweep's way to pass arguments
    bid = decoding.make("bid:rho=0.9:num_samples=8", FakeACT())
    assert (bid.rho, bid.num_samples, bid.num_mode) == (0.9, 8, 3)
    # `defaults` (the sweep's --config.bid_samples) sits under the suffixes, and other decoders ignore it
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
