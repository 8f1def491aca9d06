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
    """--compare=dtype=float32: each bf16 cell against the fp32 cell of the same decoder, noise,
    setting and sampler (Newcombe's interval for success, Newcombe's Table II example (a) as the
    rates), the baseline cells unchanged, "inside" meaning inside the baseline's interval; a
    missing, doubled or absent baseline or field is a clear error."""
    import math

    import pytest

    from experiments.merge_sweeps import compare

    def cell(dtype, noise, wins, n, reward, ci, setting="nominal", denoise="ddim10", reward_ci=0.03):
        return {"dtype": dtype, "decoder": "open_loop", "noise": noise, "setting": setting, "denoise": denoise,
                "episodes": n, "success_rate": wins / n, "success_ci95": ci, "mean_max_reward": reward,
                "mean_max_reward_ci95": [reward - reward_ci, reward + reward_ci]}

    # the bf16 rate 0.8 lies inside its own wide interval but outside the baseline's narrow one
    cells = [cell("float32", 0.0, 48, 80, 0.5, [0.59, 0.61]), cell("float32", 0.0, 10, 80, 0.3, [0.0, 1.0], "shift"),
             cell("bfloat16", 0.0, 10, 80, 0.34, [0.05, 0.2], "shift"),
             cell("bfloat16", 0.0, 56, 70, 0.52, [0.0, 1.0]),
             cell("float32", 0.0, 40, 80, 0.2, [0.4, 0.6], denoise="ddim3"),
             cell("bfloat16", 0.0, 40, 80, 0.2, [0.4, 0.6], denoise="ddim3", reward_ci=math.nan)]
    out = compare(cells, "dtype", "float32")
    assert [c.get("versus") for c in out[:2]] == [None, None] and out[4].get("versus") is None
    vs = out[3]["versus"]
    assert vs["success"] == pytest.approx([0.2, 0.0524, 0.3339], abs=1e-4) and not vs["success_inside"]
    assert vs["mean_max_reward"] == pytest.approx([0.02, 0.02 - 0.03 * 2 ** 0.5, 0.02 + 0.03 * 2 ** 0.5])
    assert vs["mean_max_reward_inside"]
    assert out[2]["versus"]["success"][0] == 0.0 and out[2]["versus"]["success_inside"]  # the "shift" baseline
    assert out[5]["versus"]["success"][0] == 0.0 and "mean_max_reward" not in out[5]["versus"]  # NaN interval
    with pytest.raises(ValueError, match="no baseline cell .* 'setting': 'shift'"):
        compare(cells[:1] + cells[2:], "dtype", "float32")
    with pytest.raises(ValueError, match="two baseline cells"):
        compare(cells + [cells[0]], "dtype", "float32")
    with pytest.raises(ValueError, match="no cell has dtype=fp32; its values: \\['bfloat16', 'float32'\\]"):
        compare(cells, "dtype", "fp32")
    with pytest.raises(ValueError, match="1 of 7 cells have no field 'dtype'"):
        compare(cells + [{k: v for k, v in cells[0].items() if k != "dtype"}], "dtype", "float32")
