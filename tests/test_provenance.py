"""Results name the code that made them: the commit (with the diff's hash when the tree has
uncommitted changes), and no script writes published results from such a tree unless asked."""

from __future__ import annotations

import hashlib
import re
import subprocess

import pytest

from aloha_jax.utils import io
from experiments import cli


@pytest.fixture
def checkout(tmp_path, monkeypatch):
    """A git checkout with one committed file, standing in for the repository."""
    git = lambda *a: subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *a], cwd=tmp_path,
                                    check=True, capture_output=True, text=True).stdout
    (tmp_path / "code.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", "code.py")
    git("commit", "-qm", "first")
    monkeypatch.setattr(io, "repo_root", lambda: str(tmp_path))
    monkeypatch.delenv("ALOHA_JAX_GIT_COMMIT", raising=False)
    return tmp_path, git("rev-parse", "HEAD").strip()


def test_a_dirty_tree_may_not_publish_unless_forced_and_then_names_its_diff(checkout):
    root, head = checkout
    results, scratch = str(root / "results" / "exp"), str(root / "workdir" / "exp")
    assert io.published(results) and io.published(str(root / "benchmarks" / "results" / "x.json"))
    assert not io.published(scratch) and not io.published(str(root / "results_old"))
    (root / "notes.txt").write_text("untracked files do not count\n")
    assert io.git_commit() == head
    cli.check_publishable({"workdir": results}, allow_dirty=False)

    (root / "code.py").write_text("x = 2\n")
    with pytest.raises(ValueError, match=r"--workdir=.*uncommitted changes.*--allow_dirty"):
        cli.check_publishable({"workdir": results}, allow_dirty=False)
    with pytest.raises(ValueError, match=r"--out="):
        cli.check_publishable({"workdir": scratch, "out": str(root / "benchmarks" / "results" / "x.json")},
                              allow_dirty=False)
    cli.check_publishable({"workdir": scratch}, allow_dirty=False)  # scratch folders are not published
    cli.check_publishable({"workdir": results}, allow_dirty=True)
    forced = io.git_commit()
    diff = subprocess.run(["git", "diff", "HEAD"], cwd=root, capture_output=True, text=True).stdout
    assert forced == f"{head}-dirty-{hashlib.sha256(diff.encode()).hexdigest()[:12]}"
    (root / "code.py").write_text("x = 3\n")
    other = io.git_commit()
    assert re.fullmatch(rf"{head}-dirty-[0-9a-f]{{12}}", other) and other != forced  # another diff, another hash
