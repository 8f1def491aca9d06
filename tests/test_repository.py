"""The repository as a product: the README starts with its two commands, CI runs the second, and
nothing in the tree is about moving work onto a particular GPU machine."""

from __future__ import annotations

import os
import re
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# words of the glue that carries work to a GPU machine without a package registry (it lives
# outside the repository)
GLUE = re.compile(r"whl_lite|lite_wheels|barrier|refused|warm machine|\blease\b", re.IGNORECASE)


def readme_commands() -> list[str]:
    text = open(os.path.join(ROOT, "README.md")).read()
    return re.findall(r"```bash\n(.*?)\n```", text, re.S)


def tracked_files() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=60)
        return [f for f in out.stdout.splitlines() if os.path.isfile(os.path.join(ROOT, f))]
    except (OSError, subprocess.SubprocessError):  # a tree without git: every file but build output
        files = []
        for folder, dirs, names in os.walk(ROOT):
            dirs[:] = [d for d in dirs if d not in (".git", "workdir", "__pycache__", ".pytest_cache", "build")
                       and not d.endswith(".egg-info")]
            files += [os.path.relpath(os.path.join(folder, n), ROOT) for n in names]
        return files


def test_readme_starts_with_the_main_job_and_the_test_command():
    text = open(os.path.join(ROOT, "README.md")).read()
    assert text.startswith("# aloha_jax\n\n```bash\n"), text[:200]
    main, tests = readme_commands()[:2]
    assert main.startswith("pip install -e '.[test]' && python -m experiments.") and "\n" not in main
    assert tests.endswith("python -m pytest") and "\n" not in tests


def test_ci_runs_the_readme_test_command():
    ci = open(os.path.join(ROOT, ".ci", "run")).read().splitlines()
    assert readme_commands()[1] in ci


def test_no_file_is_about_a_particular_gpu_machine():
    hits = []
    for path in tracked_files():
        if path == "tests/test_repository.py":
            continue  # it names the words
        try:
            text = open(os.path.join(ROOT, path), encoding="utf-8").read()
        except UnicodeDecodeError:
            continue  # binary: checkpoints, plots
        hits += [f"{path}:{n + 1}" for n, line in enumerate(text.splitlines()) if GLUE.search(line)]
    assert not hits, hits[:20]
