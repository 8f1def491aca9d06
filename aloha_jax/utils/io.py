"""Atomic, code-free file output: temp file in the same folder, then rename."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str):
    """Yields a temporary path beside `path`; renamed onto `path` only if the block succeeds."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o644)  # mkstemp makes it private; outputs are meant to be shared
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def atomic_dir(path: str):
    """Yields a temporary folder beside `path` (absent or empty); renamed onto `path` only if the
    block succeeds, so a reader never sees a half-written folder."""
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="." + os.path.basename(os.path.abspath(path)) + ".", dir=parent)
    try:
        yield tmp
        os.chmod(tmp, 0o755)  # mkdtemp makes it private
        if os.path.isdir(path) and not os.listdir(path):
            os.rmdir(path)
        os.rename(tmp, path)
    finally:
        if os.path.exists(tmp):
            shutil.rmtree(tmp)


def read_json(path: str):
    """The JSON object in `path`; an unreadable file raises a one-line ValueError naming it (a
    missing one: FileNotFoundError, for the caller to say what was expected there)."""
    try:
        with open(path) as f:
            return json.load(f)
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read {path}: {type(e).__name__}: {e}") from None


def write_json(path: str, obj) -> None:
    """Atomically, sorted keys; a file meant to be published goes through `write_result`."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2, sort_keys=True)
            f.write("\n")


def write_result(path: str, obj) -> None:
    """A results file (sweeps, evaluations, benchmarks, demo summaries): `write_json` of
    `portable(obj)`, so that it names no folder of the machine it ran on, however its paths were
    typed."""
    write_json(path, portable(obj))


# An absolute path inside a string: a '/' that starts the string or follows a space, '=', ',',
# ':' (a search path), a bracket or a quote; it runs to the next such separator (a ':' only
# where another path follows it, so "episodes.npz:cell0" stays whole).
_ABSOLUTE = re.compile(r"""(?:(?<=^)|(?<=[\s=,:(\['"]))/(?:[^\s=,:()\[\]'"]|:(?!/))+""")
OUTSIDE = "<outside>"


def portable(obj, root: str | None = None):
    """`obj` (a JSON tree) with each absolute path in its strings made portable: relative to
    `root` (default: the repository) where it lies inside it, else `<outside>/` and its last
    component, so that a published file names no folder of the machine it ran on and no such
    path reads as one of the repository's."""
    root = os.path.abspath(root or repo_root())

    def one(match):
        path = os.path.normpath(match.group(0))
        if _inside(path, root):
            return os.path.relpath(path, root)
        return f"{OUTSIDE}/{os.path.basename(path)}" if os.path.basename(path) else path

    if isinstance(obj, str):
        return _ABSOLUTE.sub(one, obj)
    if isinstance(obj, dict):
        return {k: portable(v, root) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [portable(v, root) for v in obj]
    return obj


def repo_root() -> str:
    """The checkout's root folder (the one holding the aloha_jax package)."""
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def write_npz(path: str, arrays: dict[str, np.ndarray], compress: bool = False) -> None:
    """Plain numeric arrays only (np.load(..., allow_pickle=False) reads them back); `compress`:
    deflated (np.savez_compressed)."""
    for key, value in arrays.items():
        if np.asarray(value).dtype == object:
            raise ValueError(f"array {key!r} has dtype object; only numeric arrays are stored")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            (np.savez_compressed if compress else np.savez)(f, **arrays)


def card() -> str:
    """The device a result is computed on, as results record it: the accelerator's kind (e.g.
    "NVIDIA H100 80GB HBM3"), or on CPU the processor's model and thread count. Sets made on two
    CPUs can differ in the last float (XLA compiles for the processor it runs on)."""
    try:
        import jax
    except ImportError:  # a process without JAX (e.g. a reference simulator's environment) computes on the CPU
        jax = None
    d = jax.devices()[0] if jax else None
    if d is not None and d.platform != "cpu":
        return d.device_kind
    model = "cpu"
    if os.path.exists("/proc/cpuinfo"):
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "cpu")
    return f"{model} ({os.cpu_count()} threads)"


def file_digest(path: str) -> str:
    """The first 16 hex digits of the file's SHA-256: tells two data files apart (a set rebuilt on
    another CPU, or with another batch size, can differ in the last float)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def git_commit() -> str:
    """The checkout's HEAD commit, or 'unknown'; with uncommitted changes to tracked files
    '<commit>-dirty-<hash>', the hash the first 12 hex digits of the sha256 of their `git diff
    HEAD`, so that a result computed from such a tree names the code it ran.

    A source tree without its .git (an unpacked archive, a copied tree) names its commit in
    $ALOHA_JAX_GIT_COMMIT.
    """
    if os.environ.get("ALOHA_JAX_GIT_COMMIT"):
        return os.environ["ALOHA_JAX_GIT_COMMIT"]
    try:
        commit = _git("rev-parse", "HEAD").strip()
        diff = uncommitted()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + (f"-dirty-{hashlib.sha256(diff.encode()).hexdigest()[:12]}" if diff else "")


def uncommitted() -> str:
    """`git diff HEAD` of the checkout's tracked files ('' when there is none); an OSError or
    SubprocessError where there is no git checkout."""
    return _git("diff", "HEAD", "--no-color", "--no-ext-diff")


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo_root(), capture_output=True, text=True, check=True,
                          timeout=30).stdout


# The repository's folders of published figures: a result written there names a commit.
PUBLISHED = ("results", os.path.join("benchmarks", "results"))


def published(path: str) -> bool:
    """Whether `path` lies in one of the repository's PUBLISHED folders."""
    path, root = os.path.realpath(path), os.path.realpath(repo_root())
    return any(_inside(path, os.path.join(root, d)) for d in PUBLISHED)


def _inside(path: str, folder: str) -> bool:
    """Whether normalised path `path` is `folder` or lies under it."""
    return path == folder or path.startswith(folder + os.sep)
