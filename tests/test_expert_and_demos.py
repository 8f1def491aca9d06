import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aloha_jax.utils import io, stats
from aloha_jax.data import demos
from aloha_jax.experts import PushTExpert, make, tunables


def test_expert_succeeds_on_random_resets(pusht_demo_run):
    """generate_demos' own count over 8 random resets (seed 3); 991/1000 on 1000 resets
    (benchmarks/RESULTS.md), 6 of 8 is a loose floor."""
    out, _ = pusht_demo_run
    summary = json.loads(open(os.path.join(out, "summary.json")).read())
    assert summary["episodes"] == 8 and summary["successes"] >= 6, summary


def test_expert_strategies_give_distinct_trajectories(pusht):
    """The same two resets pushed clockwise and counter-clockwise: the agent's paths part."""
    env, _, step = pusht
    expert = PushTExpert(env)
    act = jax.jit(expert.act)
    reset_to = jax.jit(env.reset_to)
    for init in ([100.0, 100.0, 300.0, 300.0, 0.5], [400.0, 200.0, 200.0, 350.0, 2.0]):
        paths = []
        for strategy in (0, 1):
            state, es = reset_to(jax.random.PRNGKey(0), jnp.asarray(init)), expert.init(jax.random.PRNGKey(1), strategy)
            path = []
            for _ in range(40):
                action, es = act(es, state)
                state = step(state, action)
                path.append(np.asarray(state.obs[:2]))
            paths.append(np.stack(path))
        assert np.abs(paths[0] - paths[1]).max() > 20.0  # going round the other side changes the path


def test_expert_overrides_change_that_expert_only(pusht):
    """An override reaches the expert's actions (a shorter lookahead: a PD target nearer the
    agent), leaves the class's default and a fresh expert as they were, and is refused for a
    setting the expert lacks."""
    env, _, step = pusht
    state = jax.jit(env.reset_to)(jax.random.PRNGKey(0), jnp.asarray([100.0, 100.0, 300.0, 300.0, 0.5]))
    first = {}
    for name, over in (("default", None), ("short", {"lookahead": 5.0})):
        expert = make("pusht", env, overrides=over)
        first[name] = np.asarray(expert.act(expert.init(jax.random.PRNGKey(1), 0), state)[0])
        assert tunables(expert)["lookahead"] == (5.0 if over else 50.0)
    agent = np.asarray(state.obs[:2])
    assert np.linalg.norm(first["short"] - agent) < np.linalg.norm(first["default"] - agent) - 10.0
    assert PushTExpert.lookahead == 50.0 and tunables("pusht")["lookahead"] == 50.0
    with pytest.raises(ValueError, match=r"unknown expert setting 'grasp_height' for pusht; valid settings: \['lookahead'"):
        make("pusht", env, overrides={"grasp_height": 0.004})


def test_no_expert_for_unknown_env(pusht):
    with pytest.raises(ValueError, match=r"no expert for environment 'nope'.*'pusht'"):
        make("nope", pusht[0])


def test_wilson_interval_known_values():
    lo, hi = stats.wilson_interval(991, 1000)
    assert lo == pytest.approx(0.98302, abs=1e-4) and hi == pytest.approx(0.99526, abs=1e-4)
    assert stats.wilson_interval(0, 10)[0] == 0.0 and stats.wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert stats.wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    with pytest.raises(ValueError):
        stats.wilson_interval(3, 2)


def test_difference_interval_matches_newcombe():
    """Newcombe (1998), Table II, method 10: examples (a), (b) and (d)."""
    assert stats.difference_interval(56, 70, 48, 80) == pytest.approx((0.2, 0.0524, 0.3339), abs=1e-4)
    assert stats.difference_interval(9, 10, 3, 10) == pytest.approx((0.6, 0.1705, 0.8090), abs=1e-4)
    assert stats.difference_interval(5, 56, 0, 29) == pytest.approx((0.0893, -0.0381, 0.1926), abs=1e-4)


def test_mean_interval_stays_inside_the_values_range():
    """A bounded metric's interval (coverage in [0, 1]) never leaves its bounds, where the normal
    approximation alone would: mean 0.25 of four values, half-width 0.49, so 0.25 - 0.49 < 0."""
    m, lo, hi = stats.mean_interval(np.array([0.0, 0.0, 0.0, 1.0]))
    assert m == 0.25 and lo == 0.0 and hi == pytest.approx(0.74)
    assert stats.mean_interval(np.array([1.0, 1.0, 1.0, 0.0]))[2] == 1.0
    m, lo, hi = stats.mean_interval(np.linspace(0.4, 0.6, 1001))
    half = 1.96 * np.std(np.linspace(0.4, 0.6, 1001), ddof=1) / np.sqrt(1001)
    assert (lo, hi) == pytest.approx((0.5 - half, 0.5 + half))  # inside the range: the plain interval
    assert np.isnan(stats.mean_interval(np.array([0.3]))[1])


def test_generate_demos_writes_dataset_and_summary(pusht_demo_run):
    out, res = pusht_demo_run
    summary = json.loads(open(os.path.join(out, "summary.json")).read())
    assert set(summary) == {"env", "episodes", "successes", "success_rate", "success_ci95"}
    assert summary["episodes"] == 8 and summary["env"] == "pusht"
    assert summary["success_rate"] == pytest.approx(summary["successes"] / 8)
    assert summary["success_ci95"] == list(stats.wilson_interval(summary["successes"], 8))
    assert f"expert success {summary['successes']}/8" in res.stdout
    meta = json.loads(open(os.path.join(out, "meta.json")).read())
    assert meta["strategy_names"] == ["counter_clockwise", "clockwise"] and meta["git_commit"]
    assert meta["card"] == io.card()  # sets made on two CPUs may differ in the last float
    assert meta["seed"] == 3 and "--episodes=8" in meta["command"]
    assert meta["expert_config"] == tunables("pusht")  # the settings the demos were made with
    assert meta["command"].startswith("python -m experiments.generate_demos ")  # no machine path
    data = demos.load(out)
    n = len(data["action"])
    assert data["obs"].shape == (n, 5) and data["state"].shape == (n, 5) and data["action"].shape == (n, 2)
    assert len(data["episode_ends"]) == summary["successes"] and data["episode_ends"][-1] == n
    assert data["initial_state"].shape == (summary["successes"], 5)
    # Each kept episode ends on its first success.
    ends = data["episode_ends"]
    assert np.all(data["success"][ends - 1] == 1)
    starts = np.concatenate([[0], ends[:-1]])
    assert all(data["success"][s:e - 1].sum() == 0 for s, e in zip(starts, ends))
    assert set(np.unique(data["strategy"])) <= {0, 1}
    assert not [f for f in os.listdir(out) if f.endswith(".tmp")]  # no temp files left behind


def test_demo_stats_script_names_each_set_by_digest_and_device(pusht_demo_run, tmp_path):
    """experiments.demo_stats on the 8-episode set: its row counts what demos.npz holds and
    names the file's digest and the device that made it, so a page can tell two rebuilt sets apart."""
    import subprocess
    import sys

    out, _ = pusht_demo_run
    res = subprocess.run([sys.executable, "-m", "experiments.demo_stats", f"--demos={out}", "--max_episodes=0",
                          f"--out={tmp_path / 'stats.json'}"], cwd=os.path.dirname(os.path.dirname(__file__)),
                         env=dict(os.environ, JAX_PLATFORMS="cpu"), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    row = json.loads((tmp_path / "stats.json").read_text())["sets"][out]
    assert row["episodes"] == len(demos.load(out)["episode_ends"])
    assert row["sha256"] == io.file_digest(os.path.join(out, "demos.npz")) and len(row["sha256"]) == 16
    assert row["card"] == io.card()


def test_corrupt_or_wrong_dataset_is_rejected(tmp_path):
    (tmp_path / "demos.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="cannot read dataset"):
        demos.load(str(tmp_path))
    np.savez(tmp_path / "demos.npz", action=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"lacks keys \['reward'"):
        demos.load(str(tmp_path))
    with pytest.raises(ValueError, match="no dataset at"):
        demos.load(str(tmp_path / "missing"))


def test_stored_demos_are_a_function_of_their_seed(pusht, pusht_demo_dir):
    """The dataset generate_demos wrote is what `demos.collect` gives again for its flags (the
    same compiled program, from the persistent cache), and another seed gives other episodes."""
    env, _, _ = pusht
    stored = demos.load(pusht_demo_dir)
    again, counts = demos.collect(env, PushTExpert(env), seed=3, num_episodes=8, batch_size=8, max_steps=300)
    for key in ("obs", "action", "reward", "initial_state", "episode_seed", "strategy", "episode_ends"):
        np.testing.assert_array_equal(again[key], stored[key])
    other, _ = demos.collect(env, PushTExpert(env), seed=4, num_episodes=8, batch_size=8, max_steps=300)
    assert not np.array_equal(other["initial_state"][:1], stored["initial_state"][:1])


def test_a_run_with_no_success_leaves_no_stale_dataset(tmp_path):
    """demos.write with nothing kept removes an older run's demos.npz beside the new summary."""
    (tmp_path / "demos.npz").write_bytes(b"an older run's dataset")
    summary = demos.summary("pusht", {"episodes": 2, "successes": 0})
    demos.write(str(tmp_path), {}, {"env": "pusht"}, summary)
    assert json.loads((tmp_path / "summary.json").read_text())["success_rate"] == 0.0
    assert not (tmp_path / "demos.npz").exists() and (tmp_path / "meta.json").exists()
