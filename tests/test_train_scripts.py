"""experiments.train and experiments.evaluate end to end on a small real Push-T dataset, the
fused rollout's contract, and clear errors on bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--config.policy.down_dims=(16,32)", "--config.policy.step_embed_dim=16", "--config.policy.groups=4",
        "--config.policy.num_inference_steps=2", "--config.train.num_steps=20", "--config.train.batch_size=16",
        "--config.train.log_every=10", "--config.train.ckpt_every=10", "--config.eval.episodes=4",
        "--config.eval.batch_size=4", "--config.eval.max_steps=30", "--progress=false"]


def _run(module, *args):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=900)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory, pusht_demo_dir):
    run = str(tmp_path_factory.mktemp("run") / "dp")
    res = _run("experiments.train", "--config=experiments/configs/pusht_diffusion.py:runlocal",
               f"--config.dataset={pusht_demo_dir}", f"--workdir={run}", *TINY)
    assert res.returncode == 0, res.stderr[-3000:]
    return run, res


def test_train_script_writes_a_run_and_evaluates_it(trained_run):
    run, res = trained_run
    assert "trained 20 steps" in res.stdout and "success" in res.stdout
    for f in ("config.json", "norm_stats.npz", "metrics.jsonl", "eval.json"):
        assert os.path.exists(os.path.join(run, f)), f
    assert os.listdir(os.path.join(run, "tensorboard"))
    meta = json.load(open(os.path.join(run, "config.json")))
    assert meta["config"]["train"]["num_steps"] == 20 and meta["git_commit"]
    ev = json.load(open(os.path.join(run, "eval.json")))["summary"]
    assert ev["episodes"] == 4 and 0 <= ev["success_rate"] <= 1 and 0 <= ev["mean_max_coverage"] <= 1
    lo, hi = ev["success_ci95"]
    assert lo <= ev["success_rate"] <= hi
    steps = [json.loads(l)["step"] for l in open(os.path.join(run, "metrics.jsonl"))]
    assert steps == [10, 20]


def test_evaluate_script_reports_the_run(trained_run, tmp_path):
    run, _ = trained_run
    res = _run("experiments.evaluate", f"--workdir={run}", "--episodes=3", "--batch_size=3", "--seed=3",
               "--weights=params")
    assert res.returncode == 0, res.stderr[-3000:]
    ev = json.load(open(os.path.join(run, "eval.json")))["summary"]
    assert ev["episodes"] == 3 and ev["weights"] == "params" and ev["checkpoint_step"] == 20
    assert "pusht [open_loop, step 20]: success" in res.stdout and "mean_max_coverage" in res.stdout


def test_train_script_errors_are_one_line(tmp_path, pusht_demo_dir):
    res = _run("experiments.train", "--config=experiments/configs/pusht_diffusion.py:runlocal",
               f"--config.dataset={tmp_path}/none", f"--workdir={tmp_path}/r", "--progress=false")
    assert res.returncode != 0 and "no dataset at" in res.stderr
    assert not os.path.exists(tmp_path / "r" / "config.json")
    res = _run("experiments.train", "--config=experiments/configs/pusht_diffusion.py:bogus", f"--workdir={tmp_path}/r")
    assert res.returncode != 0 and "unknown config option" in res.stderr
    res = _run("experiments.train", "--config=experiments/configs/pusht_diffusion.py:runlocal",
               "--config.train.lr_typo=1", f"--workdir={tmp_path}/r")
    assert res.returncode != 0 and "lr_typo" in res.stderr
    # A dataset of the wrong env: ALOHA-sized obs for Push-T.
    res = _run("experiments.train", "--config=experiments/configs/pusht_diffusion.py:runlocal,keypoints",
               f"--config.dataset={pusht_demo_dir}", f"--workdir={tmp_path}/r", "--progress=false")
    assert res.returncode == 2 and "observations have shape" in res.stderr
    res = _run("experiments.evaluate", f"--workdir={tmp_path}/none")
    assert res.returncode == 2 and "no trained run" in res.stderr


def test_fused_rollout_equals_a_step_by_step_python_loop(trained_run):
    """The one-jit rollout against a host loop: jitted policy call per replan, env.step per step."""
    from aloha_jax import decoding, rollout, runs
    from aloha_jax.evaluate import episode_keys

    run, _ = trained_run
    _, env, policy, params, _ = runs.load(run)
    dec = decoding.make("open_loop", policy)
    steps, keys = 10, episode_keys(1, 2)
    fn = jax.jit(rollout.make_rollout(env, policy, dec, steps, record=True))
    fused, again = jax.device_get(fn(params, keys)), jax.device_get(fn(params, keys))
    for k in fused:  # a function of the keys
        np.testing.assert_array_equal(fused[k], again[k])
    assert fused["action"].shape == (2, steps, 2) and fused["state"].shape == (2, steps, 5)
    assert fused["success"].shape == (2,) and fused["max_coverage"].shape == (2,)
    sample = jax.jit(policy.sample_chunk, static_argnums=3)
    from conftest import jitted

    _, reset, step = jitted("pusht")  # the run's env (Push-T, state), compiled once per session
    for e in range(2):
        k_reset, _, _, k_loop = (jax.random.fold_in(keys[e], i) for i in range(4))
        state = reset(k_reset)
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
    # A finished episode stops changing: the rollout's per-episode select keeps a done state.
    s0 = reset(keys[0])
    pair = jax.tree.map(lambda x: jnp.stack([x, x]), s0)
    pair = pair.replace(done=jnp.array([1.0, 0.0]))
    new = jax.tree.map(lambda x: jnp.stack([x, x]), step(s0, jnp.array([400.0, 400.0])))
    frozen = rollout._where(pair.done < 0.5, new, pair)
    np.testing.assert_array_equal(np.asarray(frozen.data.qpos[0]), np.asarray(s0.data.qpos))
    assert not np.array_equal(np.asarray(frozen.data.qpos[1]), np.asarray(s0.data.qpos))


SHARDED_ROLLOUT = r"""
import sys, jax, numpy as np
from aloha_jax import decoding, evaluate, runs
_, env, policy, params, _ = runs.load(sys.argv[1])
dec = decoding.make("open_loop", policy)
keys = evaluate.episode_keys(0, 8)
out = [evaluate.Evaluator(env, policy, dec, 8, devices=d, batch_size=8).episodes(params, keys)[0]
       for d in (jax.devices()[:1], jax.devices())]
for k in out[0]:
    np.testing.assert_allclose(out[0][k], out[1][k], rtol=1e-4, atol=1e-4)
print("ROLLOUT OK", len(jax.devices()))
"""


@pytest.fixture(scope="module")
def sharded_checks(trained_run):
    """One subprocess with 8 virtual CPU devices runs the trainer's and the rollout's sharding
    checks, each reporting on its own (a failure in one still lets the other run)."""
    from tests.test_policies_train import SHARDED

    script = ("import traceback, sys\n"
              f"for name, code in (('step', {SHARDED!r}), ('rollout', {SHARDED_ROLLOUT!r})):\n"
              "    try:\n        exec(compile(code, name, 'exec'), {'__name__': name})\n"
              "    except Exception:\n        print(name.upper(), 'FAILED'); traceback.print_exc()\n")
    run, _ = trained_run
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=8", JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-c", script, run], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=900)


def test_sharded_step_equals_single_device_step(sharded_checks):
    """Params replicated, batch sharded over 8 devices: the same update as on one device."""
    assert "STEP OK" in sharded_checks.stdout, sharded_checks.stdout[-2000:] + sharded_checks.stderr[-3000:]


def test_sharded_rollout_equals_unsharded(sharded_checks):
    assert "ROLLOUT OK 8" in sharded_checks.stdout, sharded_checks.stdout[-2000:] + sharded_checks.stderr[-3000:]


def test_sweep_script_writes_table_files_and_rejects_bad_input(tmp_path):
    """experiments.sweep on the shipped small policies, a tiny grid: files, cells, CI bounds."""
    out = tmp_path / "sweep"
    res = _run("experiments.sweep", "--policy=experiments/policies/pusht_small",
               "--weak_policy=experiments/policies/pusht_small_weak", "--decoders=open_loop@4",
               "--noise=0,1.5", "--episodes=3", "--batch_size=3", "--max_steps=6",
               "--inference_steps=1", f"--workdir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    r = json.load(open(out / "results.json"))
    # (BID through the script is the README's main job; its selection is tested in test_decoding.)
    assert r["complete"] is True and r["git_commit"] and r["config"]["decoders"] == ["open_loop@4"]
    assert [(c["decoder"], c["noise"]) for c in r["cells"]] == [("open_loop@4", 0.0), ("open_loop@4", 1.5)]
    for c in r["cells"]:
        lo, hi = c["success_ci95"]
        assert c["episodes"] == 3 and lo <= c["success_rate"] <= hi and c["nan_episodes"] == 0
    assert len(open(out / "results.csv").read().strip().splitlines()) == 3
    assert (out / "success_vs_noise.png").stat().st_size > 1000
    assert "| open_loop@4 |" in res.stdout
    bad = _run("experiments.sweep", "--policy=experiments/policies/pusht_small", "--decoders=open_loop,bogus",
               f"--workdir={tmp_path}/bad")
    assert bad.returncode == 2 and "unknown decoder 'bogus'" in bad.stderr
    assert not os.path.exists(tmp_path / "bad" / "results.json")
