"""The scripts end to end on a small real Push-T dataset: train, evaluate, export, sweep and
label_chunks, each as a user runs it (their bad input: tests/test_bad_input.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from aloha_jax.utils import io
from aloha_jax.utils.stats import wilson_interval

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--config.policy.down_dims=(16,32)", "--config.policy.step_embed_dim=16", "--config.policy.groups=4",
        "--config.policy.num_inference_steps=2", "--config.train.num_steps=20", "--config.train.batch_size=16",
        "--config.train.log_every=10", "--config.train.ckpt_every=10", "--config.eval.episodes=4",
        "--config.eval.batch_size=4", "--config.eval.max_steps=30", "--progress=false"]


def _run(module, *args, extra_env=None):
    env = dict(os.environ, JAX_PLATFORMS="cpu", **(extra_env or {}))
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=900)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory, pusht_demo_dir):
    run = str(tmp_path_factory.mktemp("run") / "dp")
    res = _run("experiments.train", "--config=experiments/configs/pusht_diffusion.py:runlocal,state",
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
    assert meta["dataset_sha256"] == io.file_digest(os.path.join(meta["config"]["dataset"], "demos.npz"))
    assert meta["card"] == io.card() and json.load(open(os.path.join(run, "eval.json")))["card"] == io.card()
    ev = json.load(open(os.path.join(run, "eval.json")))["summary"]
    assert ev["episodes"] == 4 and ev["success_rate"] == ev["successes"] / 4
    assert ev["success_ci95"] == list(wilson_interval(ev["successes"], 4))
    lo, hi = ev["mean_max_coverage_ci95"]
    assert 0.0 <= lo <= ev["mean_max_coverage"] <= hi <= 1.0  # clipped to the values' range
    lines = [json.loads(l) for l in open(os.path.join(run, "metrics.jsonl"))]
    assert [m["step"] for m in lines] == [10, 20, 20] and "loss" in lines[1]
    assert lines[2]["eval/success_rate"] == ev["success_rate"] and "loss" not in lines[2]  # the final evaluation
    assert os.listdir(os.path.join(run, "tensorboard"))  # its scalars too


def test_evaluate_script_reports_the_run(trained_run, tmp_path, pusht_demo_dir):
    run, _ = trained_run
    out = tmp_path / "eval"
    res = _run("experiments.evaluate", f"--policy={run}", f"--workdir={out}", "--episodes=4", "--batch_size=4",
               "--seed=3", "--weights=params")
    assert res.returncode == 0, res.stderr[-3000:]
    ev = json.load(open(out / "eval.json"))["summary"]
    assert ev["episodes"] == 4 and ev["weights"] == "params" and ev["checkpoint_step"] == 20
    assert "pusht [open_loop, step 20]: success" in res.stdout and "mean_max_coverage" in res.stdout
    # --seed=3 is the fixture demos' seed: the episodes whose seeds a kept demo has start from its state
    from aloha_jax.utils.seeds import episode_seeds

    kept = set(np.load(os.path.join(pusht_demo_dir, "demos.npz"))["episode_seed"].tolist())
    overlap = len(kept.intersection(episode_seeds(3, 4).tolist()))
    assert overlap > 0 and ev["train_seed_overlap"] == overlap
    assert f"warning: {overlap} episodes start from training demos' initial states" in res.stdout


def test_sweep_script_writes_table_files(tmp_path):
    """experiments.sweep on the shipped small policies, a tiny grid: files, cells, CI bounds."""
    out = tmp_path / "sweep"
    # A git_commit() that answers differently on every call, as HEAD would if a commit landed
    # while a long sweep ran: results.json must hold the answer read before the first cell.
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(
        f"import sys\nsys.path.insert(0, {ROOT!r})\n"  # the checkout, wherever the package is installed from
        "from aloha_jax.utils import io\n_calls = []\n"
        "def git_commit():\n    _calls.append(1)\n    return f'commit-{len(_calls)}'\n"
        "io.git_commit = git_commit\n")
    res = _run("experiments.sweep", "--config.policy=experiments/policies/pusht_dp",
               "--config.weak_policy=experiments/policies/pusht_dp_weak", "--config.decoders=open_loop@4",
               "--config.noise=0,1.5", "--config.episodes=3", "--config.batch_size=3", "--config.max_steps=6",
               "--config.policy_overrides=num_inference_steps=1;dtype=bfloat16", "--config.settings=nominal,pose",
               "--config.init_shift=20", "--config.video_decoders=open_loop@4", f"--workdir={out}",
               extra_env={"PYTHONPATH": os.pathsep.join(filter(None, [str(hook), os.environ.get("PYTHONPATH")]))})
    assert res.returncode == 0, res.stderr[-3000:]
    r = json.load(open(out / "results.json"))
    assert r["git_commit"] == "commit-1", r["git_commit"]
    assert r["card"] == io.card() and r["card"]  # the device the cells ran on, e.g. the CPU's model
    # (BID through the script is the README's main job; its selection is tested in test_decoding.)
    assert r["complete"] is True and r["config"]["decoders"] == ["open_loop@4"]
    assert r["config"]["unet"] == "small"  # the shipped policy's widths, by name
    assert [(c["decoder"], c["setting"], c["noise"]) for c in r["cells"]] == [
        ("open_loop@4", s, n) for s in ("nominal", "pose") for n in (0.0, 1.5)]
    for c in r["cells"]:
        k = round(c["success_rate"] * 3)
        assert c["episodes"] == 3 and c["success_ci95"] == list(wilson_interval(k, 3)) and c["nan_episodes"] == 0
        assert c["dtype"] == "bfloat16" and c["denoise"] == "ddim1"  # the overrides, recorded per cell
    # per-episode outcomes beside the cells, one set per cell, agreeing with its counts; the same
    # episodes under every setting and level, so cells can be compared pair by pair
    from aloha_jax.eval import report

    outcomes = report.read_outcomes(str(out), r["cells"])
    for c, o in zip(r["cells"], outcomes):
        assert c["outcomes"].startswith("episodes.npz:cell") and len(o["success"]) == 3
        assert int(o["success"].sum()) == round(c["success_rate"] * 3) and np.all(o["nan"] == 0)
        assert np.mean(o["max_reward"]) == pytest.approx(c["mean_max_reward"], abs=1e-6)
    # the noise levels of a setting share their episodes; the moved objects of 'pose' are another set
    sets = {c["setting"]: {x["episode_set"] for x in r["cells"] if x["setting"] == c["setting"]} for c in r["cells"]}
    assert [len(v) for v in sets.values()] == [1, 1] and sets["nominal"] != sets["pose"]
    assert "episodes=3;steps=6" in next(iter(sets["nominal"]))
    assert len(open(out / "results.csv").read().strip().splitlines()) == 5
    assert (out / "success_vs_noise.png").stat().st_size > 1000
    assert "| open_loop@4 [nominal] |" in res.stdout and "| open_loop@4 [pose] |" in res.stdout
    # Progress as plain lines off a terminal, with the rate; a video of one of the cell's episodes.
    assert "open_loop@4 [pose] noise 1.50: 100% 18/18 [" in res.stderr and "ep-step/s]" in res.stderr
    from aloha_jax.utils import video

    frames, fps = video.read_mp4(str(out / "videos" / "side_by_side_noise1.5.mp4"))
    assert fps == 10 and frames.shape[1:] == (256 + 24, 256, 3) and frames.std() > 10


def test_a_stopped_sweep_resumes_where_it_stopped(tmp_path):
    """A sweep killed right after its second cell (its first decoder's last), run again with
    --resume, keeps those cells (not run again) and ends with the cells and per-episode outcomes
    of an uninterrupted sweep; another config's results are refused."""
    from aloha_jax.eval import report

    args = ["--config.policy=experiments/policies/pusht_dp", "--config.decoders=open_loop@4,open_loop@8",
            "--config.noise=0,1.5", "--config.episodes=3", "--config.batch_size=3", "--config.max_steps=6",
            "--config.policy_overrides=num_inference_steps=1", "--progress=false"]
    hook = tmp_path / "hook"  # the process dies as soon as the first cell is saved
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(
        f"import os, sys\nsys.path.insert(0, {ROOT!r})\n"
        "from aloha_jax.eval import report\n_write = report.write_sweep\n"
        "_saves = []\ndef write_sweep(*a, **k):\n    _write(*a, **k)\n    _saves.append(1)\n"
        "    if len(_saves) == 2:\n        os._exit(9)\n"
        "report.write_sweep = write_sweep\n")
    killed = _run("experiments.sweep", *args, f"--workdir={tmp_path}/s",
                  extra_env={"PYTHONPATH": os.pathsep.join(filter(None, [str(hook), os.environ.get("PYTHONPATH")]))})
    assert killed.returncode == 9, killed.stderr[-3000:]
    first = json.load(open(tmp_path / "s" / "results.json"))
    assert first["complete"] is False and len(first["cells"]) == 2
    resumed = _run("experiments.sweep", *args, "--resume", f"--workdir={tmp_path}/s")
    whole = _run("experiments.sweep", *args, f"--workdir={tmp_path}/w")
    assert resumed.returncode == 0 and whole.returncode == 0, resumed.stderr[-3000:] + whole.stderr[-3000:]
    assert resumed.stdout.count("(resumed)") == 2
    a, b = (json.load(open(tmp_path / d / "results.json")) for d in ("s", "w"))
    assert a["complete"] is True and [c["wall_s"] for c in a["cells"][:2]] == [c["wall_s"] for c in first["cells"]]
    strip = lambda cs: [{k: v for k, v in c.items() if k != "wall_s"} for c in cs]
    assert strip(a["cells"]) == strip(b["cells"]) and len(a["cells"]) == 4
    for x, y in zip(report.read_outcomes(str(tmp_path / "s"), a["cells"]),
                    report.read_outcomes(str(tmp_path / "w"), b["cells"])):
        assert x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)
    other = _run("experiments.sweep", *args, "--config.episodes=4", "--resume", f"--workdir={tmp_path}/s")
    assert other.returncode == 2 and "resume:" in other.stderr and "differs in episodes" in other.stderr, \
        other.stderr[-2000:]


def test_export_writes_a_small_run_folder_that_loads_as_the_run(trained_run, tmp_path):
    from aloha_jax import runs

    run, _ = trained_run
    out = tmp_path / "exported"
    res = _run("experiments.export", f"--policy={run}", f"--workdir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert sorted(os.listdir(out)) == ["checkpoints", "config.json", "norm_stats.npz"]
    assert oct(os.stat(out).st_mode & 0o777) == oct(0o755)
    meta = json.load(open(out / "config.json"))
    assert meta["exported_from"]["step"] == 20 and meta["train_episode_seeds"]
    _, _, _, a, step = runs.load(run)
    _, _, _, b, step_b = runs.load(str(out))
    assert step == step_b == 20
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_label_chunks_writes_labels_and_their_distribution_elsewhere(pusht_demo_dir, tmp_path):
    before = sorted(os.listdir(pusht_demo_dir))
    out = tmp_path / "labels"
    res = _run("experiments.label_chunks", f"--demos={pusht_demo_dir}", f"--workdir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    assert sorted(os.listdir(pusht_demo_dir)) == before  # the demos folder is only read
    labels = np.load(out / "chunk_labels.npz")
    n = len(np.load(os.path.join(pusht_demo_dir, "demos.npz"))["action"])
    assert labels["label"].shape == (n,) and list(labels["sizes"]) == [5, 10, 15, 20, 25, 30]
    dist = json.load(open(out / "chunk_labels.json"))["distribution"]["all"]
    assert dist["steps"] == n and abs(sum(dist[str(k)] for k in labels["sizes"]) - 1.0) < 1e-6
    assert "| all |" in res.stdout
