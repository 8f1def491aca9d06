"""experiments.merge_sweeps: the cells of several sweeps in one table, each with its policy."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _sweep(folder, horizon, rate, complete=True, policy=None, run=None, commit="abc"):
    os.makedirs(folder)
    cell = {"decoder": "open_loop", "noise": 0.0, "episodes": 10, "success_rate": rate, "success_ci95": [0.0, 1.0],
            "mean_max_reward": rate, "mean_max_reward_ci95": [rate / 2, rate]}
    with open(os.path.join(folder, "results.json"), "w") as f:
        json.dump({"config": {"policy": "diffusion", "policy_run": run or f"runs/k{horizon}", "policy_step": 2000,
                              "command": str(folder),
                              "policy_config": {"policy": policy or {"horizon": horizon}}},
                   "git_commit": commit, "complete": complete, "cells": [cell]}, f)


def test_merged_cells_carry_their_policy_and_keys(tmp_path):
    _sweep(tmp_path / "k1", 1, 0.1)
    _sweep(tmp_path / "k10", 10, 0.4)
    out = tmp_path / "merged"
    res = subprocess.run([sys.executable, "-m", "experiments.merge_sweeps", f"--sweeps={tmp_path}/k1,{tmp_path}/k10",
                          "--keys=chunk=policy.horizon", "--plot=chunk", "--band=0.70,0.88", f"--workdir={out}"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (out / "by_chunk.png").stat().st_size > 1000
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


def test_a_sweep_of_a_dirty_tree_is_merged_only_when_forced(tmp_path):
    _sweep(tmp_path / "k1", 1, 0.1, commit="abc-dirty-0123456789ab")
    args = [sys.executable, "-m", "experiments.merge_sweeps", f"--sweeps={tmp_path}/k1", f"--workdir={tmp_path}/out"]
    res = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "uncommitted changes (abc-dirty-0123456789ab)" in res.stderr, res.stderr[-2000:]
    assert not (tmp_path / "out").exists()  # --allow_dirty merges it: test_partial_merges_...


def test_partial_merges_an_unfinished_sweep_and_the_table_names_no_machine_folder(tmp_path):
    """--partial takes a sweep that stopped early and lists it; the merged file's paths are
    relative to the repository (inside it) or a folder's own name (outside it), never absolute."""
    _sweep(tmp_path / "k1", 1, 0.1, complete=False, run=f"{tmp_path}/runs/k1", commit="abc-dirty-0123456789ab")
    _sweep(tmp_path / "k10", 10, 0.4, run=os.path.join(ROOT, "workdir", "runs", "k10"))
    out = tmp_path / "merged"
    res = subprocess.run([sys.executable, "-m", "experiments.merge_sweeps", f"--sweeps={tmp_path}/k1,{tmp_path}/k10",
                          "--partial", "--allow_dirty", f"--workdir={out}"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    merged = json.load(open(out / "results.json"))
    assert [c["checkpoint"] for c in merged["cells"]] == ["<outside>/k1@2000", "workdir/runs/k10@2000"]
    assert merged["config"]["incomplete_sweeps"] == ["<outside>/k1"]
    assert merged["config"]["sweep_commits"] == ["abc-dirty-0123456789ab", "abc"]  # forced, and named
    text = (out / "results.json").read_text()
    assert str(tmp_path) not in text and ROOT not in text


def test_portable_rewrites_absolute_paths_only():
    from aloha_jax.utils import io

    doc = {"cmd": "python -m x --policy=/tmp/a/run --workdir=/repo/out/t", "cells": ["/repo/r/e.npz:cell0"],
           "units": "env-steps/s", "rel": "workdir/a", "n": 3, "env": "PYTHONPATH=/a/b:/repo/c",
           "quoted": "open('/tmp/x/y.json') (/repo/z)"}
    assert io.portable(doc, root="/repo") == {
        "cmd": "python -m x --policy=<outside>/run --workdir=out/t", "cells": ["r/e.npz:cell0"],
        "units": "env-steps/s", "rel": "workdir/a", "n": 3, "env": "PYTHONPATH=<outside>/b:c",
        "quoted": "open('<outside>/y.json') (z)"}


def test_a_sweep_writes_repository_paths_however_they_were_typed(tmp_path):
    from aloha_jax.eval import report
    from aloha_jax.utils import io

    run = os.path.join(ROOT, "experiments", "policies", "pusht_dp")
    cell = {"decoder": "open_loop", "setting": "nominal", "noise": 0.0, "episodes": 2, "success_rate": 0.5,
            "success_ci95": [0.1, 0.9], "mean_max_reward": 0.5, "wall_s": 1.0}
    report.write_sweep(str(tmp_path), [cell], {"policy_run": run, "command": f"python -m x --workdir={tmp_path}"},
                       "abc", True, "cpu")
    written = io.read_json(str(tmp_path / "results.json"))
    assert written["config"]["policy_run"] == "experiments/policies/pusht_dp"
    assert written["config"]["command"] == f"python -m x --workdir=<outside>/{tmp_path.name}"


def test_a_cell_two_sweeps_both_ran_is_kept_once_unless_its_outcome_differs():
    from experiments.merge_sweeps import drop_repeats

    cell = {"checkpoint": "runs/dp@40000", "decoder_spec": "open_loop", "decoder": "open_loop", "noise": 1.0,
            "episode_set": "seed=1;episodes=10", "episodes": 10, "success_rate": 0.3, "mean_max_reward": 0.5}
    other = {**cell, "decoder_spec": "ema", "decoder": "ema"}
    assert drop_repeats([cell, other, dict(cell)]) == ([cell, other], 1)
    changed = {**cell, "success_rate": 0.4}
    assert drop_repeats([cell, changed]) == ([cell, changed], 0)
    import numpy as np  # equal totals, other episodes: both stay
    a, b = ({**cell, "_outcomes": {"success": np.array(x)}} for x in ([1, 0, 0], [0, 0, 1]))
    assert drop_repeats([a, b])[1] == 0 and drop_repeats([a, dict(a)])[1] == 1


def test_after_a_repeat_each_cell_still_names_its_own_sweeps_episodes():
    from experiments.merge_sweeps import drop_repeats, merge

    cell = lambda rate: {"decoder": "open_loop", "noise": 1.0, "episode_set": "s", "episodes": 10,
                         "success_rate": rate, "mean_max_reward": rate, "outcomes": "episodes.npz:cell0"}
    sweep = lambda rate: {"config": {"policy": "diffusion", "policy_run": "runs/dp", "policy_step": 1,
                                     "policy_config": {}},
                          "cells": [cell(rate)]}
    cells, repeats = drop_repeats(merge([sweep(0.3), sweep(0.3), sweep(0.9)], ["A", "B", "C"], {}))
    assert repeats == 1 and [c["outcomes"] for c in cells] == ["A/episodes.npz:cell0", "C/episodes.npz:cell0"]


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


def test_paired_interval_reduces_to_the_independent_one_and_covers():
    """stats.paired_difference_interval: with uncorrelated pairs (phi = 0) it is Newcombe's
    independent interval; on pairs correlated as two decoders on the same episodes it is
    narrower and still covers the true difference about 95% of the time."""
    import numpy as np
    import pytest

    from aloha_jax.utils import stats

    # both 10, only a 10, only b 10, neither 10: ad - bc = 0, so phi = 0
    a = np.array([1] * 10 + [1] * 10 + [0] * 10 + [0] * 10)
    b = np.array([1] * 10 + [0] * 10 + [1] * 10 + [0] * 10)
    assert stats.paired_difference_interval(a, b) == pytest.approx(stats.difference_interval(20, 40, 20, 40))
    rng = np.random.default_rng(0)
    covered, widths, n = 0, [], 200
    for _ in range(2000):  # an episode's difficulty drives both decoders: strongly correlated outcomes
        hard = rng.random(n)
        x, y = hard < 0.55, hard < 0.50  # true difference 0.05
        x ^= rng.random(n) < 0.03  # and a little independent luck
        p_true = 0.55 * 0.97 + 0.45 * 0.03 - 0.50
        d, lo, hi = stats.paired_difference_interval(x, y)
        covered += lo <= p_true <= hi
        widths.append((hi - lo) / np.diff(stats.difference_interval(int(x.sum()), n, int(y.sum()), n)[1:])[0])
    assert 0.93 <= covered / 2000 <= 0.98, covered / 2000
    assert np.median(widths) < 0.6  # the pairing removes most of the spread the two rates share
    with pytest.raises(ValueError, match="equal-length 1-D"):
        stats.paired_difference_interval(a, b[:-1])


def test_compare_pairs_cells_of_the_same_episodes():
    """Vanilla solves episodes 0-59 of 100, BID the same and 60-69 too: paired, +0.10 is
    resolved (the interval excludes 0), while as independent samples (another episode set) the
    same rates 0.70 against 0.60 overlap 0; mean max reward paired the same way."""
    import numpy as np
    import pytest

    from aloha_jax.utils import stats
    from experiments.merge_sweeps import compare

    def cell(decoder, solved, horizon, episode_set="seed=0;episodes=100"):
        success = (np.arange(100) < solved).astype(np.uint8)
        reward = np.where(success, 1.0, 0.5).astype(np.float32)
        lo, hi = stats.wilson_interval(solved, 100)
        return {"decoder": decoder, "noise": 0.0, "setting": "nominal", "denoise": "ddim3", "action_horizon": horizon,
                "episodes": 100, "success_rate": solved / 100, "success_ci95": [lo, hi],
                "mean_max_reward": float(reward.mean()), "mean_max_reward_ci95": [0.7, 0.9],
                "episode_set": episode_set, "_outcomes": {"success": success, "max_reward": reward}}

    cells = [cell("closed_loop", 60, 1), cell("bid", 70, 1), cell("open_loop", 50, 8), cell("bid_open", 55, 8),
             cell("ema", 70, 1, episode_set="seed=1;episodes=100")]
    out = compare(cells, "decoder", "closed_loop,open_loop")
    bid, bid_open, ema = out[1]["versus"], out[3]["versus"], out[4]["versus"]
    assert bid["paired"] and bid["baseline"] == "closed_loop" and bid["success"][0] == pytest.approx(0.1)
    assert bid["success"][1] > 0 and bid["success"] == pytest.approx(
        list(stats.paired_difference_interval(cells[1]["_outcomes"]["success"], cells[0]["_outcomes"]["success"])))
    assert bid["mean_max_reward"][0] == pytest.approx(0.05) and bid["mean_max_reward"][1] > 0
    assert bid_open["paired"] and bid_open["baseline"] == "open_loop"  # the open-loop pair at horizon 8
    assert not ema["paired"] and ema["success"][0] == pytest.approx(0.1) and ema["success"][1] < 0
    assert ema["success"] == pytest.approx(list(stats.difference_interval(70, 100, 60, 100)))
    # a baseline value that holds a '+' (the setting pose+obs) is one baseline
    shifted = [{**c, "setting": "pose+obs" if c["decoder"] == "closed_loop" else "pose"} for c in cells[:2]]
    with pytest.raises(ValueError, match="no baseline cell"):
        compare(shifted, "setting", "pose+obs")  # bid's 'pose' cell has its own decoder's baseline only
    out = compare([{**c, "decoder": "bid"} for c in shifted], "setting", "pose+obs")
    assert out[1]["versus"]["baseline"] == "pose+obs" and out[1]["versus"]["paired"]


def test_the_noise_plot_draws_either_metric_with_its_intervals(tmp_path):
    """plot_success_vs_noise puts success or mean score on its axis; an unknown metric is named."""
    import pytest

    from aloha_jax.eval import report

    cells = [{"decoder": d, "decoder_spec": d, "noise": n, "success_rate": 0.3, "success_ci95": [0.2, 0.4],
              "mean_max_reward": 0.7, "mean_max_reward_ci95": [0.6, 0.8], "action_horizon": 1}
             for d in ("closed_loop", "ema") for n in (0.0, 1.0)]
    for metric in ("success_rate", "mean_max_reward"):
        report.plot_success_vs_noise(cells, str(tmp_path / f"{metric}.png"), "t", metric=metric)
        assert (tmp_path / f"{metric}.png").stat().st_size > 1000
    assert (tmp_path / "success_rate.png").read_bytes() != (tmp_path / "mean_max_reward.png").read_bytes()
    with pytest.raises(ValueError, match="metric 'coverage': not one of"):
        report.plot_success_vs_noise(cells, str(tmp_path / "x.png"), "t", metric="coverage")


def test_a_sweep_in_a_changed_scene_names_it_in_each_cells_setting():
    """Cells of sweeps run with --env_config are never one condition with the task's own: their
    setting names the change, so --compare pairs each cell with its own scene's baseline."""
    from experiments.merge_sweeps import compare, merge

    def sweep(env_config, rates):
        cells = [{"decoder": d, "noise": 0.0, "setting": s, "episodes": 10, "success_rate": r,
                  "success_ci95": [0.0, 1.0]} for (d, s), r in rates.items()]
        return {"config": {"policy": "adaptive", "policy_run": "runs/a", "policy_step": 5, "env_config": env_config,
                           "policy_config": {}}, "cells": cells}

    plain = sweep("", {("k30", "nominal"): 0.6, ("sched", "nominal"): 0.5})
    moved = sweep("goal_move=0.06", {("k30", "nominal"): 0.3, ("sched", "nominal"): 0.4, ("k30", "obs"): 0.2})
    cells = merge([plain, moved], ["a", "b"], {})
    assert [c["setting"] for c in cells] == ["nominal", "nominal", "goal_move=0.06", "goal_move=0.06",
                                             "goal_move=0.06+obs"]
    for c, horizon in zip(cells, (30, None, 30, None, 30)):  # a fixed chunk's horizon, a gate's none
        c["action_horizon"] = horizon
    out = compare(cells[:4], "decoder", "k30")
    assert [round(c["versus"]["success"][0], 3) for c in out if "versus" in c] == [-0.1, 0.1]
