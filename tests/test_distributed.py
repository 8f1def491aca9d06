"""A sweep across processes (JAX's multi-process runtime, gloo collectives on the CPU) computes the
single-process table: `experiments.sweep` run as 2 processes of one CPU device each on localhost,
the episodes sharded over the global mesh of 2 devices, against the same command as one process.
Process 0 writes the files; every process holds every episode's results. The policy is the tiny
random-weight Diffusion Policy of test_rollout_sharding (the contract needs no trained one)."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.test_rollout_sharding import EPISODES, STEPS, tiny_pusht_policy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DECODERS, NOISE = "closed_loop,open_loop", "0,1.5"

# experiments.sweep as `python -m` runs it (cli: the distributed flags, joining the processes,
# the guarded main), which also saves what this process holds of each cell's episodes
# (`Hooks.on_episodes`) and its process and device counts to argv[1], beside the script's own files.
HARNESS = r"""
import dataclasses
import sys
import numpy as np
from experiments import cli
from experiments import sweep as script
from aloha_jax.eval import sweep_job

side, sys.argv = sys.argv[1], ["experiments.sweep", *sys.argv[2:]]
held, inner = {}, sweep_job.sweep


def sweep(*args, hooks, **kwargs):
    def keep(name, setting, level, result):
        held.update({f"{name}/{level:g}/{k}": v for k, v in result.items()})
        if hooks.on_episodes is not None:
            hooks.on_episodes(name, setting, level, result)
    return inner(*args, hooks=dataclasses.replace(hooks, on_episodes=keep), **kwargs)


def main(argv):
    import jax

    sweep_job.sweep = sweep
    status = script.main(argv)
    np.savez(side, processes=jax.process_count(), devices=len(jax.devices()), **held)
    return status


cli.run(main)
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A run folder (config.json, norm_stats.npz, one orbax checkpoint) of the tiny policy, in a
    Push-T whose success needs 15% coverage, which some of its short episodes reach."""
    import envs
    import ml_collections
    import orbax.checkpoint as ocp

    from aloha_jax import runs

    run = str(tmp_path_factory.mktemp("run") / "tiny")
    policy, params = tiny_pusht_policy(envs.load("pusht"))
    cfg = ml_collections.ConfigDict({"env": "pusht", "obs_type": "state", "env_config": "success_threshold=0.15",
                                     "policy": policy.config.to_dict(), "eval": {"weights": "params", "seed": 100000}})
    runs.write(run, cfg, policy.normalizer)
    with ocp.CheckpointManager(os.path.join(run, runs.CHECKPOINTS)) as mgr:
        mgr.save(0, args=ocp.args.Composite(state=ocp.args.StandardSave({"params": params})))
        mgr.wait_until_finished()
    return run


@pytest.fixture(scope="module")
def sweeps(run_folder, tmp_path_factory):
    """The sweep as 2 processes and as 1, all three started at once -> {name: (its --workdir,
    its side file's arrays)} for "p0", "p1" (the two processes of one run) and "single"."""
    root = tmp_path_factory.mktemp("sweeps")
    flags = [f"--config.policy={run_folder}", f"--config.decoders={DECODERS}", f"--config.noise={NOISE}",
             f"--config.episodes={EPISODES}", f"--config.batch_size={EPISODES}", f"--config.max_steps={STEPS}",
             "--progress=false"]
    port = free_port()
    runs = {"p0": ["--coordinator=localhost:%d" % port, "--num_processes=2", "--process_id=0"],
            "p1": ["--coordinator=localhost:%d" % port, "--num_processes=2", "--process_id=1"], "single": []}
    # One CPU device a process, whatever device count the calling environment asks for.
    xla = re.sub(r"--xla_force_host_platform_device_count=\S+", "", os.environ.get("XLA_FLAGS", "")).strip()
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=xla)
    procs, logs, t0 = {}, {}, time.perf_counter()
    for name, extra in runs.items():
        cmd = [sys.executable, "-c", HARNESS, str(root / f"{name}.npz"), *flags, *extra, f"--workdir={root / name}"]
        logs[name] = open(root / f"{name}.log", "w+")
        procs[name] = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=logs[name], stderr=subprocess.STDOUT, text=True)
    try:
        # Poll all three: a process that fails leaves its partner waiting on it, so stop at the first.
        while any(p.poll() is None for p in procs.values()) and time.perf_counter() - t0 < 600:
            if any(p.poll() not in (None, 0) for p in procs.values()):
                break
            time.sleep(0.5)
        failed = [name for name, p in procs.items() if p.poll() != 0]
        for name in failed:
            logs[name].seek(0)
        assert not failed, "\n".join(f"{name} exited {procs[name].poll()} (None: still running):\n"
                                      f"{logs[name].read()[-4000:]}" for name in failed)
    finally:
        for name, p in procs.items():
            if p.poll() is None:
                p.kill()
                p.wait()
            logs[name].close()
    return {name: (root / name, dict(np.load(root / f"{name}.npz"))) for name in runs}


def test_two_processes_each_see_the_global_mesh(sweeps):
    for name in ("p0", "p1"):
        _, held = sweeps[name]
        assert int(held["processes"]) == 2 and int(held["devices"]) == 2, name
    _, held = sweeps["single"]
    assert int(held["processes"]) == 1 and int(held["devices"]) == 1


def test_the_sweep_across_processes_equals_the_single_process_one(sweeps):
    """The table process 0 wrote equals the single process's, cell for cell, and each process
    holds every episode's results (gathered), equal to the single process's."""
    written, _ = sweeps["p0"]
    alone, single = sweeps["single"]
    cells = json.loads((written / "results.json").read_text())
    reference = json.loads((alone / "results.json").read_text())
    assert cells["complete"] and len(cells["cells"]) == len(DECODERS.split(",")) * len(NOISE.split(","))
    for got, want in zip(cells["cells"], reference["cells"], strict=True):
        assert (got["decoder"], got["noise"], got["episodes"]) == (want["decoder"], want["noise"], EPISODES)
        assert got["success_rate"] == want["success_rate"], (got, want)
        np.testing.assert_allclose(got["mean_max_reward"], want["mean_max_reward"], rtol=1e-5, atol=1e-6)
        assert got["seed_success_rates"] == want["seed_success_rates"]
    assert (written / "results.csv").exists() and (written / "success_vs_noise.png").exists()
    # Episodes that differ, some solved: a table that a wrong gather would change.
    assert 0 < sum(c["success_rate"] for c in reference["cells"]) < len(reference["cells"])
    assert all(np.ptp(single[k]) > 0 for k in single if k.endswith("max_reward"))
    for name in ("p0", "p1"):
        _, held = sweeps[name]
        assert sorted(held) == sorted(single), name
        for key in (k for k in single if "/" in k):
            assert held[key].shape[0] == EPISODES, (name, key, held[key].shape)
            np.testing.assert_allclose(held[key], single[key], rtol=1e-5, atol=1e-5, err_msg=f"{name} {key}")


def test_only_process_0_writes(sweeps):
    workdir, _ = sweeps["p1"]
    assert not workdir.exists() or not any(workdir.iterdir()), sorted(os.listdir(workdir))


def test_bad_launch_values_are_refused():
    """A launch no run can use fails before JAX starts, saying what is wrong (the scripts' one-line
    errors: test_bad_input)."""
    from aloha_jax.utils import distributed

    for args, message in [(("", 2, 0), "2 processes need a coordinator"),
                          (("localhost:1234", 2, 2), "process_id must be in [0, num_processes = 2), got 2"),
                          (("localhost", 2, 1), "coordinator must be HOST:PORT"),
                          (("localhost:0", 2, 1), "coordinator must be HOST:PORT"),
                          (("", 0, 0), "num_processes must be >= 1")]:
        with pytest.raises(ValueError, match=re.escape(message)):
            distributed.check(*args)
    distributed.initialize("", 1, 0)  # one process: nothing to join
    distributed.initialize("localhost:1234", 1, 0)
