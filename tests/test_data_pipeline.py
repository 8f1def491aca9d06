"""Training windows, normalisation and the seeded batch sampler."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from aloha_jax.data import dataset, demos, normalize


def test_window_indices_pad_at_episode_edges():
    ends = np.array([4, 7])
    oi, ai, pad = dataset.window_indices(ends, obs_horizon=2, horizon=4)
    assert oi.shape == (7, 2) and ai.shape == (7, 4) and pad.shape == (7, 4)
    # Step 0: the observation before the start repeats step 0; actions start one step back.
    np.testing.assert_array_equal(oi[0], [0, 0])
    np.testing.assert_array_equal(ai[0], [0, 0, 1, 2])
    # Step 3, the first episode's last: actions past its end repeat step 3 and are flagged.
    np.testing.assert_array_equal(ai[3], [2, 3, 3, 3])
    np.testing.assert_array_equal(pad[3], [False, False, True, True])
    # The second episode never reaches into the first.
    np.testing.assert_array_equal(oi[4], [4, 4])
    np.testing.assert_array_equal(ai[4], [4, 4, 5, 6])
    assert not pad[4].any()
    with pytest.raises(ValueError, match="obs_horizon"):
        dataset.window_indices(ends, obs_horizon=3, horizon=2)


def test_normalizer_ranges_and_round_trip():
    rng = np.random.default_rng(0)
    obs = {"agent_pos": rng.uniform(0, 512, (100, 2)).astype(np.float32),
           "pixels": rng.integers(0, 256, (100, 4, 4, 3)).astype(np.uint8)}
    action = np.concatenate([rng.normal(3, 2, (100, 1)), np.full((100, 1), 7.0)], 1).astype(np.float32)
    for mode in normalize.MODES:
        norm = normalize.fit(obs, action, mode)
        y = np.asarray(norm.normalize("action", action))
        assert np.all(np.isfinite(y))
        if mode == "minmax":
            assert y[:, 0].min() == pytest.approx(-1, abs=1e-5) and y[:, 0].max() == pytest.approx(1, abs=1e-5)
        else:
            assert y[:, 0].mean() == pytest.approx(0, abs=1e-4) and y[:, 0].std() == pytest.approx(1, abs=1e-3)
        np.testing.assert_allclose(y[:, 1], 0.0, atol=1e-6)  # a constant dim is only shifted
        np.testing.assert_allclose(np.asarray(norm.unnormalize("action", y)), action, rtol=1e-5, atol=1e-4)
        pix = np.asarray(norm.normalize_obs(obs)["pixels"])
        assert pix.min() >= -1 and pix.max() <= 1
        again = normalize.Normalizer.from_arrays(norm.to_arrays())
        np.testing.assert_array_equal(np.asarray(again.normalize("obs/agent_pos", obs["agent_pos"])),
                                      np.asarray(norm.normalize("obs/agent_pos", obs["agent_pos"])))
    with pytest.raises(ValueError, match="mode"):
        normalize.fit(obs, action, "bogus")
    with pytest.raises(ValueError, match="no normalisation statistics"):
        norm.normalize("nope", action)
    # meanstd floors a nearly constant dim's std at MIN_STD: a 0.05 deviation maps to 5, not 5000
    tiny = np.stack([np.full(100, 1.0), 1.0 + rng.normal(0, 1e-3, 100)], 1).astype(np.float32)
    near = normalize.fit(obs, tiny, "meanstd")
    off = np.asarray(near.normalize("action", np.array([[1.0, 1.05]], np.float32)))
    assert off[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert abs(off[0, 1]) == pytest.approx(0.05 / normalize.MIN_STD, rel=0.05)


def test_nested_observations_flatten_to_dataset_keys():
    """gym-aloha's nested observation becomes the flat keys datasets store (obs.<key>); a key that
    would occur twice is an error, not a silent overwrite."""
    x, y = np.zeros((2, 3)), np.ones((2, 14))
    assert normalize.flatten_obs({"pixels": {"top": x, "angle": x}, "agent_pos": y}).keys() == {
        "pixels.top", "pixels.angle", "agent_pos"}
    assert normalize.flatten_obs(y) is y
    with pytest.raises(ValueError, match=r"observation keys \['pixels.top'\] occur both nested and flat"):
        normalize.flatten_obs({"pixels.top": x, "pixels": {"top": x}})


def test_dataset_loads_real_demos_and_sampler_is_seeded(pusht_demo_dir):
    before = sorted(os.listdir(pusht_demo_dir))
    data, norm, seeds = dataset.load(pusht_demo_dir, obs_horizon=2, horizon=16)
    dataset.check_compatible(data, envs.load("pusht"))
    np.testing.assert_array_equal(seeds, np.load(os.path.join(pusht_demo_dir, "demos.npz"))["episode_seed"])
    n = data.num_windows
    sampler = jax.jit(dataset.make_sampler(data, 32, seed=5), static_argnums=())
    b0, b0_again, b1 = sampler(data, 0), sampler(data, 0), sampler(data, 1)
    assert b0["obs"].shape == (32, 2, 5) and b0["action"].shape == (32, 16, 2) and b0["action_is_pad"].shape == (32, 16)
    np.testing.assert_array_equal(np.asarray(b0["action"]), np.asarray(b0_again["action"]))
    assert not np.array_equal(np.asarray(b0["action"]), np.asarray(b1["action"]))
    # A loop's shared epoch orders give the same batches as per-step ones, across an epoch's end.
    s = dataset.make_sampler(data, 32, seed=5)
    first = s.per_epoch - 2
    perms = jax.jit(s.epoch_perms, static_argnums=1)(first, 4)
    for step in range(first, first + 4):
        np.testing.assert_array_equal(np.asarray(s(data, step, perms)["action"]), np.asarray(s(data, step)["action"]))
    # Loading writes nothing beside the demos; the statistics are a function of the data.
    assert sorted(os.listdir(pusht_demo_dir)) == before
    _, norm2, _ = dataset.load(pusht_demo_dir, obs_horizon=2, horizon=16)
    for k, v in norm.to_arrays().items():
        np.testing.assert_array_equal(norm2.to_arrays()[k], v)
    with pytest.raises(ValueError, match="exceeds"):
        dataset.make_sampler(data, n + 1, 0)


def test_a_prefix_of_the_episodes_cuts_steps_and_episode_rows_alike(pusht_demo_dir):
    """max_episodes=3 (a data-size study): the windows, statistics and seeds of the first three
    episodes alone, as if the folder held only those."""
    arrays = demos.load(pusht_demo_dir)
    first = demos.first_episodes(arrays, 3)
    ends = arrays["episode_ends"]
    assert first["episode_ends"].tolist() == ends[:3].tolist() and len(first["action"]) == ends[2]
    assert first["episode_seed"].tolist() == arrays["episode_seed"][:3].tolist() and len(first["initial_state"]) == 3
    np.testing.assert_array_equal(first["obs"], arrays["obs"][:ends[2]])
    assert demos.first_episodes(arrays, 0) is arrays and demos.first_episodes(arrays, 99) is arrays
    data, norm, seeds = dataset.load(pusht_demo_dir, obs_horizon=2, horizon=16, max_episodes=3)
    whole, _, _ = dataset.load(pusht_demo_dir, obs_horizon=2, horizon=16)
    assert seeds.tolist() == arrays["episode_seed"][:3].tolist() and data.num_windows < whole.num_windows
    ref = normalize.fit(dataset.obs_arrays(first), first["action"], "minmax")
    for k, v in norm.to_arrays().items():
        np.testing.assert_array_equal(ref.to_arrays()[k], v)


def test_dataset_that_does_not_fit_the_env_is_rejected(pusht_demo_dir):
    data, _, _ = dataset.load(pusht_demo_dir, obs_horizon=1, horizon=4)
    with pytest.raises(ValueError, match="observations have shape"):
        dataset.check_compatible(data, envs.load("pusht", obs_type="keypoints"))
    with pytest.raises(ValueError, match="actions have size"):
        dataset.check_compatible(data.replace(action=jnp.zeros((data.action.shape[0], 3))), envs.load("pusht"))


def test_wrong_action_rank_is_rejected(tmp_path, pusht_demo_dir):
    import shutil

    from aloha_jax.data import demos

    arrays = demos.load(pusht_demo_dir)
    arrays["action"] = arrays["action"][:, 0]
    d = tmp_path / "bad"
    shutil.copytree(pusht_demo_dir, d)
    from aloha_jax.utils import io

    io.write_npz(str(d / "demos.npz"), arrays)
    with pytest.raises(ValueError, match=r"'action' must be \[steps, action_size\]"):
        dataset.load(str(d), 1, 4)


def test_train_seed_overlap_counts_evaluation_episodes_that_start_from_training_states():
    """generate_demos --seed S and an evaluation at seed S start from the same states: the demo's
    reset key split(PRNGKey(s))[0] is the rollout's fold_in(PRNGKey(s), 0). The sweep warns with
    this count; its default seed (the run's eval.seed) gives none."""
    from aloha_jax.utils.seeds import episode_seeds
    from aloha_jax.eval.evaluator import train_seed_overlap

    s = int(episode_seeds(0, 1)[0])
    k = jax.random.PRNGKey(s)
    np.testing.assert_array_equal(jax.random.split(k)[0], jax.random.fold_in(k, 0))
    train = episode_seeds(0, 5).tolist()  # what a run records of its demos (config.json)
    assert train_seed_overlap(train, range(0, 1), 10) == 5
    assert train_seed_overlap(train, range(0, 2), 3) == 3
    assert train_seed_overlap(train, range(100_000, 100_003), 1000) == 0
    assert train_seed_overlap(None, range(0, 1), 10) is None  # a run that does not record them


def test_init_from_reads_a_datasets_initial_states_or_says_what_is_wrong(pusht_demo_dir, tmp_path):
    """evaluate --init_from: the first N stored initial states, one-line errors otherwise."""
    from aloha_jax.eval.evaluator import dataset_initial_states

    env = envs.load("pusht")
    stored = np.load(f"{pusht_demo_dir}/demos.npz")["initial_state"]
    np.testing.assert_array_equal(dataset_initial_states(pusht_demo_dir, env, 2), stored[:2])
    with pytest.raises(ValueError, match="holds .* episodes' initial states, asked for 100"):
        dataset_initial_states(pusht_demo_dir, env, 100)
    with pytest.raises(ValueError, match="no dataset at"):
        dataset_initial_states(str(tmp_path), env, 1)


def test_random_shift_translates_each_camera_of_each_sample_and_leaves_state_alone():
    from aloha_jax.data import augment

    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (6, 2, 12, 16, 3), dtype=np.uint8)  # [B, T, H, W, 3]
    obs = {"pixels.top": jnp.asarray(images), "pixels.wrist": jnp.asarray(images[::-1]),
           "agent_pos": jnp.asarray(rng.normal(size=(6, 2, 14)), jnp.float32)}
    pad = 3
    out = augment.random_shift(obs, jax.random.PRNGKey(0), pad)
    np.testing.assert_array_equal(out["agent_pos"], obs["agent_pos"])
    padded = np.pad(images, [(0, 0), (0, 0), (pad, pad), (pad, pad), (0, 0)], mode="edge")
    found = []
    for b in range(6):  # every sample is one of the (2 pad + 1)^2 crops of its edge-padded image
        got = np.asarray(out["pixels.top"][b])
        hits = [(dy, dx) for dy in range(2 * pad + 1) for dx in range(2 * pad + 1)
                if np.array_equal(padded[b, :, dy:dy + 12, dx:dx + 16], got)]
        assert hits, b  # and the same crop for both observation steps (the slice covers both)
        found.append(hits[0])
    assert len(set(found)) > 1  # offsets differ between samples
    assert not np.array_equal(out["pixels.top"], out["pixels.wrist"][::-1])  # and between cameras
    np.testing.assert_array_equal(augment.random_shift(obs, jax.random.PRNGKey(0), 0)["pixels.top"], images)
    with pytest.raises(ValueError, match="pad must be >= 0"):
        augment.random_shift(obs, jax.random.PRNGKey(0), -1)
