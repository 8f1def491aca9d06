import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aloha_jax import stats
from aloha_jax.data import demos
from aloha_jax.experts import PushTExpert, make


@pytest.fixture(scope="module")
def expert_rollouts(pusht):
    """4 random resets, each solved once per strategy: 8 expert episodes of up to 300 steps."""
    env, _, _ = pusht
    expert = PushTExpert(env)

    def run(init, strategy):
        state = env.reset_to(jax.random.PRNGKey(0), init)
        es = expert.init(jax.random.PRNGKey(1), strategy)

        def body(carry, _):
            state, es, done = carry
            action, es = expert.act(es, state)
            new = env.step(state, action)
            new = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, new)
            return (new, es, done | (new.done > 0)), state.obs

        (state, _, _), obs = jax.lax.scan(body, (state, es, jnp.array(False)), None, length=300)
        return state.metrics["success"], obs

    inits = jax.jit(jax.vmap(lambda k: env.reset(k).info["init_state"]))(jax.random.split(jax.random.PRNGKey(5), 4))
    inits = jnp.concatenate([inits, inits])
    strategies = jnp.asarray([0] * 4 + [1] * 4)
    success, obs = jax.jit(jax.vmap(run))(inits, strategies)
    return np.asarray(success), np.asarray(obs)


def test_expert_succeeds_on_random_resets(expert_rollouts):
    success, _ = expert_rollouts
    # Measured 991/1000 on 1000 resets (benchmarks/RESULTS.md); 6 of 8 is a loose floor.
    assert success.sum() >= 6


def test_expert_strategies_give_distinct_trajectories(expert_rollouts):
    _, obs = expert_rollouts
    agent_gap = np.abs(obs[:4, :, :2] - obs[4:, :, :2]).max(axis=(1, 2))
    assert np.all(agent_gap > 20.0)  # going round the other side changes the path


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


def _generate(tmp_path, *flags):
    cmd = [sys.executable, "-m", "experiments.generate_demos", *flags]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=600)


def test_generate_demos_writes_dataset_and_summary(tmp_path):
    out = tmp_path / "demos"
    res = _generate(tmp_path, "--env=pusht", "--num_episodes=3", "--batch_size=3", f"--workdir={out}", "--seed=1")
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"env", "episodes", "successes", "success_rate", "success_ci95"}
    assert summary["episodes"] == 3 and summary["env"] == "pusht"
    assert summary["success_rate"] == pytest.approx(summary["successes"] / 3)
    lo, hi = summary["success_ci95"]
    assert 0 <= lo <= summary["success_rate"] <= hi <= 1
    assert "expert success" in res.stdout
    meta = json.loads((out / "meta.json").read_text())
    assert meta["strategy_names"] == ["counter_clockwise", "clockwise"] and meta["git_commit"]
    assert summary["successes"] >= 1, "the expert solved none of 3 episodes"
    data = demos.load(str(out))
    n = len(data["action"])
    assert data["obs"].shape == (n, 5) and data["state"].shape == (n, 5) and data["action"].shape == (n, 2)
    assert len(data["episode_ends"]) == summary["successes"] and data["episode_ends"][-1] == n
    assert data["initial_state"].shape == (summary["successes"], 5)
    # Each kept episode ends on its first success, and its seed replays it.
    ends = data["episode_ends"]
    assert np.all(data["success"][ends - 1] == 1)
    starts = np.concatenate([[0], ends[:-1]])
    assert all(data["success"][s:e - 1].sum() == 0 for s, e in zip(starts, ends))
    assert set(np.unique(data["strategy"])) <= {0, 1}
    assert not list(out.glob(".*tmp"))  # no temp files left behind


def test_generate_demos_bad_env_fails_cleanly(tmp_path):
    out = tmp_path / "bad"
    res = _generate(tmp_path, "--env=pushq", "--num_episodes=2", f"--workdir={out}")
    assert res.returncode != 0
    assert "unknown environment 'pushq'" in res.stderr and "'pusht'" in res.stderr
    assert not out.exists() or not any(out.iterdir())


def test_corrupt_or_wrong_dataset_is_rejected(tmp_path):
    (tmp_path / "demos.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="cannot read dataset"):
        demos.load(str(tmp_path))
    np.savez(tmp_path / "demos.npz", action=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"lacks keys \['reward'"):
        demos.load(str(tmp_path))
    with pytest.raises(ValueError, match="no dataset at"):
        demos.load(str(tmp_path / "missing"))


def test_demo_rollout_is_a_function_of_the_seed(pusht):
    env, _, _ = pusht
    rollout = demos.make_rollout(env, PushTExpert(env), max_steps=20)
    seeds = jax.numpy.asarray(demos.episode_seeds(3, 2))
    a, b = jax.device_get(rollout(seeds)), jax.device_get(rollout(seeds))
    for key in ("obs", "action", "reward", "initial_state", "strategy"):
        np.testing.assert_array_equal(a[key], b[key])
    c = jax.device_get(rollout(jax.numpy.asarray(demos.episode_seeds(4, 2))))
    assert not np.array_equal(a["initial_state"], c["initial_state"])


def test_generate_demos_with_no_success_leaves_no_stale_dataset(tmp_path):
    out = tmp_path / "again"
    out.mkdir()
    (out / "demos.npz").write_bytes(b"an older run's dataset")
    res = _generate(tmp_path, "--env=pusht", "--num_episodes=2", "--batch_size=2", "--max_steps=2",
                    f"--workdir={out}")
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 2 and summary["successes"] == 0 and summary["success_rate"] == 0.0
    assert not (out / "demos.npz").exists()
