"""Every script against bad flags and corrupt files, as a user meets them: a one-line message
naming the flag or file and what is wrong, a non-zero exit, no traceback, nothing written.

Each script's cases run in one interpreter of their own, one after another, through what
`python -m experiments.<script>` runs (`experiments.cli`: setup, flag parsing, the guarded
main); the train script's each in its own, as its config flag registers override flags once."""

from __future__ import annotations

import concurrent.futures
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from aloha_jax.data import demos

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(ROOT, "experiments", "policies", "pusht_dp")


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    """{name: path} of corrupt inputs, each a copy of a good one with one thing broken."""
    root = tmp_path_factory.mktemp("bad")

    def policy(name, fix):
        path = root / name
        shutil.copytree(SHIPPED, path)
        fix(path)
        return str(path)

    def truncate(path, keep=0.5):
        data = path.read_bytes()
        path.write_bytes(data[:int(len(data) * keep)])

    def biggest_blob(path):
        blobs = [p for p in path.rglob("ocdbt.process_0/d/*")]
        truncate(max(blobs, key=lambda p: p.stat().st_size))

    truncated = root / "demos_truncated"
    truncated.mkdir()
    np.savez(truncated / "demos.npz", action=np.zeros((100, 2), np.float32), obs=np.zeros((100, 5), np.float32))
    truncate(truncated / "demos.npz", 0.6)
    exists = root / "exists"
    exists.mkdir()
    ok = root / "demos_ok"  # a valid Push-T dataset (state observations) of one 6-step episode
    n = 6
    demos.write(str(ok), {
        "obs": np.full((n, 5), 200.0, np.float32), "state": np.full((n, 5), 200.0, np.float32),
        "action": np.full((n, 2), 200.0, np.float32), "reward": np.zeros(n, np.float32),
        "success": np.zeros(n, np.float32), "strategy": np.zeros(n, np.int32),
        "episode_index": np.zeros(n, np.int32), "step_index": np.arange(n, dtype=np.int32),
        "episode_ends": np.array([n]), "episode_seed": np.zeros(1, np.uint32),
        "initial_state": np.full((1, 5), 200.0, np.float32), "episode_strategy": np.zeros(1, np.int32),
        "episode_length": np.array([n], np.int32)}, {"env": "pusht"}, {"env": "pusht"})
    return {
        "ckpt_truncated": policy("ckpt_truncated", biggest_blob),
        "norm_garbage": policy("norm_garbage", lambda p: (p / "norm_stats.npz").write_bytes(b"garbage")),
        "norm_objects": policy("norm_objects", lambda p: np.savez(p / "norm_stats.npz", a=np.array([None], object))),
        "config_truncated": policy("config_truncated", lambda p: truncate(p / "config.json")),
        "no_run": str(root / "no_run"),
        "demos_truncated": str(truncated),
        "demos_ok": str(ok),
        "exists": str(exists),
    }


P = f"--policy={SHIPPED}"
PS = f"--config.policy={SHIPPED}"  # the sweep's
# (script, flags ({name} placeholders are `bad` paths), exit status, what the message says)
CASES = [
    ("sweep", [PS, "--config.max_steps=-3"], 2, "config.max_steps=-3: must be >= 1"),
    ("sweep", [PS, "--config.episodes=-5"], 2, "config.episodes=-5: must be >= 1"),
    ("sweep", [PS, "--config.noise=-1"], 2, "config.noise='-1': must be a list of numbers >= 0"),
    ("sweep", [PS, "--config.noise=0,loud"], 2, "config.noise='0,loud': must be a list of numbers >= 0"),
    ("sweep", [PS, "--config.noise="], 2, "config.noise='': must be a list of numbers >= 0"),
    ("sweep", [PS, "--config.decoders="], 2, "config.decoders: name at least one decoder"),
    ("sweep", [PS, "--config.seed=-1"], 2, "config.seed=-1: must be >= 0"),
    ("sweep", [PS, "--config.noise_model=gauss"], 2, "config.noise_model='gauss': valid: chunk, step"),
    ("sweep", [PS, "--config.env_config=goal_half=(0.1,0.03)"], 2,
     "config.env_config=goal_half=(0.1,0.03): unknown config key 'goal_half' for pusht"),
    ("sweep", [PS, "--config.env_config=obs_type=pixels_agent_pos"], 2, "the observation is the config's obs_type"),
    ("sweep", [PS, "--config.decoders=open_loop,bogus"], 2, "unknown decoder 'bogus'"),
    ("sweep", [PS, "--config.decoders=a=open_loop,a=closed_loop"], 2, "the label 'a' is given twice"),
    ("sweep", [PS, "--config.decoders=stage_schedule:5-0"], 2, "stage_schedule needs one chunk length >= 1 per stage"),
    ("sweep", [PS, "--config.decoders=stage_schedule:5", "--config.noise=0"], 2, "stage_schedule needs a task with a stage metric"),
    ("sweep", [PS, "--config.policy_overrides=temperature=0.5"], 2, "unknown config key 'temperature' for config.policy_overrides (diffusion policy)"),
    ("sweep", [PS, "--config.settings=nominal,wind"], 2, "unknown robustness setting 'wind'"),
    ("sweep", [PS, "--config.settings=pose"], 2, "give config.init_shift and/or config.init_yaw_deg > 0"),
    ("sweep", [PS, "--config.weak_step=5"], 2, "no checkpoint at step 5"),
    ("sweep", ["--config.policy={ckpt_truncated}"], 2, "cannot restore checkpoint step 40000"),
    ("sweep", ["--config.policy={no_run}"], 2, "no trained run at"),
    ("sweep", [], 2, "config.policy: required"),
    ("evaluate", ["--policy={norm_garbage}"], 2, "norm_stats.npz: not a file of plain numeric arrays"),
    ("evaluate", ["--policy={norm_objects}"], 2, "norm_stats.npz: not a file of plain numeric arrays"),
    ("evaluate", ["--policy={config_truncated}"], 2, "cannot read run config"),
    ("evaluate", [P, "--weights=best"], 1, "flag --weights=best"),
    ("evaluate", [P, "--episodes=-1"], 1, "flag --episodes=-1"),
    ("evaluate", [P, "--decoder=lowvar:noise_scale=x"], 2, "bad value 'x'"),
    ("evaluate", [P, "--init_from={demos_truncated}"], 2, "cannot read dataset"),
    ("train", ["--config=experiments/configs/pusht_diffusion.py:runlocal", "--config.dataset={demos_truncated}"], 2,
     "cannot read dataset"),
    ("train", ["--config=experiments/configs/pusht_diffusion.py:runlocal", "--config.dataset={no_run}"], 2,
     "no dataset at"),
    ("train", ["--config=experiments/configs/pusht_diffusion.py:runlocal,keypoints", "--config.dataset={demos_ok}"],
     2, "dataset observations have shape (5,), the env's are 18"),
    ("train", ["--config=experiments/configs/pusht_diffusion.py:bogus"], 1, "unknown config option"),
    ("train", ["--config=experiments/configs/pusht_diffusion.py:runlocal", "--config.dataset={demos_ok}"],
     2, "dataset observations have shape (5,), the env's are 20"),  # the default: Diffusion Policy's keypoints
    ("train", ["--config=experiments/configs/pusht_diffusion.py:state,image"], 1, "each pick the observation"),
    ("train", ["--config=experiments/configs/pusht_diffusion.py", "--config.train.lr_typo=1"], 1, "'lr_typo'"),
    ("import_policy", ["--lerobot=/nonexistent", "--env=aloha_transfer_cube", "--workdir={no_run}"], 2,
     "/nonexistent: no config.json (a LeRobot pretrained_model folder holds config.json and model.safetensors)"),
    ("import_policy", ["--lerobot=tests/data/lerobot/act/pretrained_model", "--env=aloha_transfer_cube", "--workdir={no_run}"], 2,
     "LeRobot ACT weights lack 'backbone.conv1.weight': model.safetensors is not a whole ACT of this config"),
    ("generate_demos", ["--env=pushq"], 2, "unknown environment 'pushq'"),
    ("generate_demos", ["--episodes=0"], 1, "flag --episodes=0"),
    ("generate_demos", ["--env_config=substeps=5"], 2, "unknown config key 'substeps' for pusht"),
    ("generate_demos", ["--obs_type=rgb"], 2, "unknown obs_type 'rgb'"),
    ("generate_demos", ["--expert_config=grasp_height=0.004"], 2, "unknown config key 'grasp_height' for pusht's expert; valid keys: ['lookahead', 'orbit_margin', 'staging']"),
    ("generate_demos", ["--env=aloha_insertion", "--expert_config=grasp_height=low"], 2, "bad value 'low' for aloha_insertion's expert config key 'grasp_height' (float)"),
    ("generate_demos", ["--demonstrator=sloppy"], 2, "unknown Push-T demonstrator 'sloppy'; valid: ['human', 'scripted', 'varied']"),
    ("merge_sweeps", ["--sweeps={no_run}", "--keys=chunk"], 2, "'chunk' is not NAME=dotted.key"),
    ("merge_sweeps", ["--sweeps={no_run}"], 2, "results.json is missing"),
    ("demo_stats", ["--demos={no_run}"], 2, "no dataset at"),
    ("demo_stats", ["--demos={demos_ok}", "--max_episodes=-1"], 1, "flag --max_episodes=-1"),
    ("merge_sweeps", ["--sweeps={no_run}", "--keys=k=policy.horizon", "--plot=chunk"], 2,
     "--plot=chunk: not one of the --keys names ['k']"),
    ("merge_sweeps", ["--sweeps={no_run}", "--keys=k=policy.horizon", "--plot=k", "--band=0.9,0.7"], 2,
     "--band=0.9,0.7: not LO,HI with 0 <= LO < HI <= 1"),
    ("merge_sweeps", ["--sweeps={no_run}", "--band=0.7,0.88"], 2, "--band: it shades the --plot, which is empty"),
    ("label_chunks", ["--demos={demos_truncated}"], 2, "cannot read dataset"),
    ("label_chunks", ["--demos={no_run}"], 2, "no dataset at"),
    ("plot_chunks", [P], 2, "has no chunk-size head"),
    ("export", [P, "--workdir={exists}"], 2, "exists; choose a new folder"),
    ("export", ["--policy={config_truncated}"], 2, "cannot read run config"),
    ("render", ["--env=pusht", "--out=clip.avi"], 2, "--out must end in .gif or .mp4"),
    ("render", ["--demos={demos_truncated}"], 2, "cannot read dataset"),
    ("render", ["--demos={demos_ok}", "--episode=5"], 2, "--episode=5 out of range"),
    ("render", ["--env=aloha_transfer_cube", "--demos={demos_ok}"], 2, "holds pusht episodes"),
    ("sweep", [PS, "--config.decoders=closed_loop", "--config.video_decoders=bid"], 2, "config.video_decoders ['bid'] are not in config.decoders"),
    ("sweep", [PS, "--num_processes=2"], 2, "2 processes need a coordinator"),
    ("sweep", [PS, "--coordinator=localhost:1234", "--num_processes=2", "--process_id=2"], 2,
     "process_id must be in [0, num_processes = 2), got 2"),
    ("sweep", [PS, "--process_id=-1"], 1, "flag --process_id=-1"),
    ("train", ["--config=experiments/configs/pusht_diffusion.py:runlocal", "--coordinator=host0", "--num_processes=2"],
     2, "coordinator must be HOST:PORT"),
    ("sweep", [PS, "--config.noise=0,1.0", "--config.decoders=bid", "--config.video_decoders=bid", "--config.video_noise=1.5"], 2,
     "config.video_noise=1.5 is not one of config.noise"),
    ("export_lerobot", ["--demos={no_run}", "--workdir={exists}"], 2, "no dataset at"),
    ("export_lerobot", ["--demos={demos_ok}", "--workdir={demos_ok}"], 2, "exists and is not an empty folder"),
    ("import_lerobot", ["--root={demos_ok}"], 2, "meta/info.json is missing (not a LeRobot dataset?)"),
    ("trace_nan", [P, "--out={exists}/trace.json"], 2, "trace_nan checks ALOHA's joint targets"),
]


WRITES_TO_OUT = ("demo_stats", "trace_nan")  # scripts with --out and no --workdir

DRIVER = r"""
import contextlib, importlib, io, json, sys
from absl import flags
from experiments import cli
cli.setup()
script, cases = sys.argv[1], json.loads(sys.argv[2])
# ml_collections reads the config file's path, and which overrides to define, off sys.argv at import
sys.argv = [script, *cases[0], *[a for case in cases[1:] for a in case if a.startswith("--config.")]]
module = importlib.import_module(f"experiments.{script}")
config = flags.FLAGS["config"].value if "config" in flags.FLAGS else None
fresh = config.to_dict() if config is not None else None  # a config dict flag's defaults
results = []
for args in cases:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        if flags.FLAGS.is_parsed():  # the last case's values back to the defaults
            flags.FLAGS.unparse_flags()
            if fresh is not None:  # overrides set the config in place
                config.update(fresh)
        try:
            argv = cli.parse_flags([script, *args])
            status = cli.guard(module.main)(argv)
        except SystemExit as e:
            status = e.code
    results.append({"status": status, "stderr": err.getvalue()})
print(json.dumps(results))
"""


@pytest.fixture(scope="module")
def outcomes(bad, tmp_path_factory):
    """{case index: (exit status, stderr, its --workdir)}, each script's cases run by DRIVER."""
    by_script = {}
    for i, (script, args, _, _) in enumerate(CASES):
        args = [a.format(**bad) for a in args]
        workdir = str(tmp_path_factory.mktemp(f"out{i}") / "out")
        if script not in WRITES_TO_OUT and not any(a.startswith("--workdir=") for a in args):
            args.append(f"--workdir={workdir}")
        # one process per script; the train script's config flag cannot be parsed twice
        by_script.setdefault(script if script != "train" else f"train{i}", []).append((i, args, workdir))
    env = dict(os.environ, JAX_PLATFORMS="cpu")

    def run(cases):
        script = CASES[cases[0][0]][0]
        return cases, subprocess.run([sys.executable, "-c", DRIVER, script, json.dumps([a for _, a, _ in cases])],
                                     cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)

    found = {}
    # two interpreters at a time: most of each one's time is its imports, which leave a core idle
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        for cases, res in pool.map(run, by_script.values()):
            assert res.returncode == 0, res.stderr[-3000:]
            results = json.loads(res.stdout.strip().splitlines()[-1])
            for (i, _, workdir), r in zip(cases, results):
                found[i] = (r["status"], r["stderr"], workdir)
    return found


@pytest.mark.parametrize("case", range(len(CASES)), ids=[f"{c[0]}:{c[3][:40]}" for c in CASES])
def test_bad_input_gets_one_clear_line(outcomes, case):
    _, _, status, message = CASES[case]
    got, stderr, workdir = outcomes[case]
    err = [line for line in stderr.splitlines() if line.strip()]
    assert got == status, (got, stderr[-2000:])
    assert "Traceback" not in stderr, stderr[-2000:]
    if status == 2:  # our own check: one line
        assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    else:  # absl's flag parsing: its line, then its pointer to --helpshort
        assert err[0].startswith("FATAL Flags parsing error") and message in err[0], err
    assert not os.path.exists(workdir) or not os.listdir(workdir), sorted(os.listdir(workdir))


@pytest.mark.parametrize("args, status, message", [
    (["--config.episodes=x"], 1, "flag --config.episodes=x"),
    (["--config.decoders=bogus"], 2, "unknown decoder 'bogus'"),
    (["--config.dtype=bfloat16"], 1, "a config override names a field the config does not have"),
])
def test_the_same_through_python_m(tmp_path, args, status, message):
    """Two of the cases as a user runs the script, through absl's app.run (`experiments.cli.run`)."""
    res = subprocess.run([sys.executable, "-m", "experiments.sweep", PS, *args, f"--workdir={tmp_path}/out"],
                         cwd=ROOT, env=dict(os.environ, JAX_PLATFORMS="cpu"), capture_output=True, text=True,
                         timeout=300)
    err = [line for line in res.stderr.splitlines() if line.strip()]
    assert res.returncode == status and message in err[0] and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert not (tmp_path / "out").exists()
