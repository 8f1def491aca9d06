"""experiments.merge_sweeps: the cells of several sweeps in one table, each with its policy."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _sweep(folder, horizon, rate, complete=True, policy=None, run=None):
    os.makedirs(folder)
    cell = {"decoder": "open_loop", "noise": 0.0, "episodes": 10, "success_rate": rate, "success_ci95": [0.0, 1.0]}
    with open(os.path.join(folder, "results.json"), "w") as f:
        json.dump({"config": {"policy": "diffusion", "policy_run": run or f"runs/k{horizon}", "policy_step": 2000,
                              "command": str(folder),
                              "policy_config": {"policy": policy or {"horizon": horizon}}},
                   "git_commit": "abc", "complete": complete, "cells": [cell]}, f)


def test_merged_cells_carry_their_policy_and_keys(tmp_path):
    _sweep(tmp_path / "k1", 1, 0.1)
    _sweep(tmp_path / "k10", 10, 0.4)
    out = tmp_path / "merged"
    res = subprocess.run([sys.executable, "-m", "experiments.merge_sweeps", f"--sweeps={tmp_path}/k1,{tmp_path}/k10",
                          "--keys=chunk=policy.horizon", f"--workdir={out}"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    merged = json.load(open(out / "results.json"))
    assert [(c["chunk"], c["success_rate"], c["checkpoint"]) for c in merged["cells"]] == [
        (1, 0.1, "runs/k1@2000"), (10, 0.4, "runs/k10@2000")]
    # the config keeps what the sweeps agree on and leaves out what differs
    assert merged["config"]["policy_step"] == 2000
    assert "policy_run" not in merged["config"] and "policy_config" not in merged["config"]
    assert merged["config"]["policy"] == "diffusion"


def test_one_policys_sweeps_name_its_size(tmp_path):
    unet = {"name": "diffusion", "down_dims": [256, 512, 1024]}
    for name, rate in (("closed", 0.9), ("open", 0.5)):
        _sweep(tmp_path / name, 16, rate, policy=unet, run="runs/dp")
    out = tmp_path / "merged"
    res = subprocess.run([sys.executable, "-m", "experiments.merge_sweeps", f"--sweeps={tmp_path}/closed,{tmp_path}/open",
                          f"--workdir={out}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    config = json.load(open(out / "results.json"))["config"]
    assert (config["unet"], config["policy_run"], config["policy_config"]["policy"]) == ("released", "runs/dp", unet)


def test_an_unfinished_sweep_or_missing_key_is_refused(tmp_path):
    _sweep(tmp_path / "k1", 1, 0.1, complete=False)
    _sweep(tmp_path / "k10", 10, 0.4)
    for sweeps, keys, message in ((f"{tmp_path}/k1", "chunk=policy.horizon", "did not finish"),
                                  (f"{tmp_path}/k10", "chunk=policy.chunk", "has no key 'policy.chunk'")):
        res = subprocess.run([sys.executable, "-m", "experiments.merge_sweeps", f"--sweeps={sweeps}", f"--keys={keys}",
                              f"--workdir={tmp_path}/out"], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, res.stderr[-2000:]
        assert not (tmp_path / "out").exists()


def test_compare_gives_each_cell_its_difference_from_the_matching_baseline():
    """--compare=dtype=float32: the bf16 cells against the fp32 cell of the same decoder and
    noise (Newcombe's interval for success; Newcombe's Table II example (a) as the rates), the
    baseline cells unchanged; a missing baseline or field is a clear error."""
    import pytest

    from experiments.merge_sweeps import compare

    def cell(dtype, decoder, noise, wins, n, reward):
        return {"dtype": dtype, "decoder": decoder, "noise": noise, "setting": "nominal", "episodes": n,
                "success_rate": wins / n, "success_ci95": [wins / n - 0.1, wins / n + 0.1],
                "mean_max_reward": reward, "mean_max_reward_ci95": [reward - 0.03, reward + 0.03]}

    cells = [cell("float32", "open_loop", 0.0, 48, 80, 0.5), cell("float32", "open_loop", 1.0, 10, 80, 0.3),
             cell("bfloat16", "open_loop", 1.0, 10, 80, 0.34), cell("bfloat16", "open_loop", 0.0, 56, 70, 0.52)]
    out = compare(cells, "dtype", "float32")
    assert [c.get("versus") for c in out[:2]] == [None, None]
    vs = out[3]["versus"]
    assert vs["success"] == pytest.approx([0.2, 0.0524, 0.3339], abs=1e-4) and not vs["success_inside"]
    assert vs["mean_max_reward"] == pytest.approx([0.02, 0.02 - 0.03 * 2 ** 0.5, 0.02 + 0.03 * 2 ** 0.5])
    assert vs["mean_max_reward_inside"] and out[2]["versus"]["success"][0] == 0.0
    with pytest.raises(ValueError, match="no baseline cell .* 'noise': 1.0"):
        compare(cells[:1] + cells[2:], "dtype", "float32")
    with pytest.raises(ValueError, match="no cell has dtype=fp32; its values: \\['bfloat16', 'float32'\\]"):
        compare(cells, "dtype", "fp32")
    with pytest.raises(ValueError, match="no cell has the field 'precision'"):
        compare(cells, "precision", "fp32")
