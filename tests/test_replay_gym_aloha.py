"""The gym-aloha replayer's bookkeeping, aloha_jax.utils.replay (the replay itself needs gym-aloha's own environment:
results/gym_aloha_replay/): success counts, Wilson intervals and agreement within the episode
and within gym-aloha's step limit; demos folders it cannot replay refused in one line."""

from __future__ import annotations

import json
import os

import pytest

from aloha_jax.utils import stats
from aloha_jax.utils import replay


def _row(ours, gym):
    errors = dict.fromkeys(("arm_joint_err_max_rad", "arm_joint_err_mean_rad", "gripper_err_max",
                            "object_err_max_m", "object_err_final_m"), 0.01)
    return {"ours_success_step": ours, "gym_success_step": gym, **errors}


def test_counts_intervals_and_agreement():
    rows = [_row(303, 300), _row(None, None), _row(250, 310), _row(120, None)]
    out = replay.summarize(rows, within=300)
    assert (out["ours_successes"], out["gym_successes"], out["agreement"]) == (3, 2, 0.75)
    # within 300 steps: ours succeeds in episodes 2 and 3, gym-aloha in episode 0 only
    assert (out["ours_successes_within_300"], out["gym_successes_within_300"]) == (2, 1)
    assert out["agreement_within_300"] == 0.25
    assert out["gym_successes_ci95"] == list(stats.wilson_interval(2, 4))
    assert out["ours_successes_within_300_ci95"] == list(stats.wilson_interval(2, 4))
    assert out["episodes_detail"] is rows and out["object_err_max_m_worst"] == 0.01


def test_folders_it_cannot_replay_are_refused(tmp_path):
    with pytest.raises(ValueError, match="--demos: an empty folder name"):
        replay.load_demos("")
    with pytest.raises(ValueError, match=f"--demos={tmp_path}: no meta.json and demos.npz there"):
        replay.load_demos(str(tmp_path))
    with open(os.path.join(tmp_path, "meta.json"), "w") as f:
        json.dump({"env": "pusht", "env_config": {"obs_type": "state"}}, f)
    open(os.path.join(tmp_path, "demos.npz"), "wb").close()
    with pytest.raises(ValueError, match=r"task 'pusht' has no gym-aloha scene; valid: \['aloha_transfer_cube'"):
        replay.load_demos(str(tmp_path))


def test_plot_draws_every_row(tmp_path):
    rows = []
    for task, folder in (("aloha_transfer_cube", "cube"), ("aloha_insertion", "former/")):
        row = replay.summarize([_row(300, 299), _row(None, 310)], within=300)
        rows.append({"task": task, "demos": folder, **row})
    path = os.path.join(tmp_path, "replay.png")
    replay.plot(rows, path)
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == ["replay.png"]  # written atomically, nothing else left


def test_runs_without_jax():
    """The replayer runs in gym-aloha's environment, which has no JAX: it imports nothing that
    imports JAX (so no `envs`), and its joint indices are envs.aloha.constants'."""
    import ast
    import subprocess
    import sys

    from envs.aloha import constants

    assert (replay.ARM_INDEX, replay.GRIPPER_INDEX) == (constants.ARM_INDEX, constants.GRIPPER_INDEX)
    for path, allowed in ((replay.__file__, {"aloha_jax.utils"}),
                          (os.path.join(os.path.dirname(__file__), "..", "experiments", "replay_gym_aloha.py"),
                           {"aloha_jax.utils", "aloha_jax.utils.replay", "experiments"})):
        tree = ast.parse(open(path).read())
        modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        modules |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        ours = {m for m in modules if m.split(".")[0] in ("aloha_jax", "envs", "experiments")}
        assert ours == allowed, (path, ours)
    # Those imports and what the script calls of them (the card, the commit) work with JAX gone.
    code = ("import sys; sys.modules['jax'] = None\n"
            "from experiments import replay_gym_aloha\n"
            "from aloha_jax.utils import replay as r\n"
            "from aloha_jax.utils import io\n"
            "row = dict.fromkeys(['arm_joint_err_max_rad', 'arm_joint_err_mean_rad', 'gripper_err_max',"
            " 'object_err_max_m', 'object_err_final_m'], 0.0)\n"
            "row.update(ours_success_step=5, gym_success_step=None)\n"
            "print(io.card()); print(r.summarize([row], 300)['ours_successes'])")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[1] == "1" and "threads" in res.stdout.splitlines()[0]
