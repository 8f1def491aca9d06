"""The code passes the linter's rule set ([tool.ruff] in pyproject.toml), so style holds in CI
without review."""
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_ruff_passes():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "aloha_jax", "envs", "experiments",
                          "benchmarks", "tests"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
