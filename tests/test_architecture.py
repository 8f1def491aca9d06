"""The import arrows of docs/architecture.md, read off the source: every import of a project
module names a part the importing part may depend on."""

from __future__ import annotations

import ast
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# part -> the parts it may import (itself always); a part is `envs`, `aloha_jax` (its __init__)
# or `aloha_jax.<stage>`.
ALLOWED = {
    "envs": set(),
    "aloha_jax": set(),
    "aloha_jax.utils": set(),
    "aloha_jax.experts": {"envs"},
    "aloha_jax.data": {"aloha_jax.utils"},
    "aloha_jax.policies": {"aloha_jax.data", "aloha_jax.utils"},
    "aloha_jax.runs": {"aloha_jax.policies", "aloha_jax.data", "aloha_jax.utils", "envs"},
    "aloha_jax.train": {"aloha_jax.runs", "aloha_jax.policies", "aloha_jax.data", "aloha_jax.utils"},
    "aloha_jax.decoding": {"aloha_jax.utils"},
    "aloha_jax.eval": {"aloha_jax.runs", "aloha_jax.policies", "aloha_jax.decoding", "aloha_jax.data", "aloha_jax.utils",
                       "envs"},
    "aloha_jax.gym": {"envs"},
}
PROJECT = ("envs", "aloha_jax", "experiments", "benchmarks", "tests")


def part_of(module: str) -> str | None:
    top = module.split(".")[0]
    if top not in PROJECT:
        return None
    if top != "aloha_jax" or module == "aloha_jax":
        return top
    return ".".join(module.split(".")[:2])


def imports(path: str) -> set[str]:
    """Every project module `path` imports (`from aloha_jax import eval` counts as aloha_jax.eval)."""
    found = set()
    for node in ast.walk(ast.parse(open(path).read(), path)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: a relative import (the arrows are checked on absolute ones)"
            found |= {f"{node.module}.{a.name}" if node.module == "aloha_jax" else node.module for a in node.names}
    return {m for m in found if part_of(m)}


def library_files():
    for top in ("envs", "aloha_jax"):
        for folder, _, files in os.walk(os.path.join(ROOT, top)):
            for f in files:
                if f.endswith(".py"):
                    path = os.path.join(folder, f)
                    module = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".").removesuffix(".__init__")
                    yield path, part_of(module)


@pytest.mark.parametrize("path, part", list(library_files()), ids=lambda x: os.path.relpath(x, ROOT) if "/" in x else x)
def test_imports_point_back_along_the_flow(path, part):
    assert part in ALLOWED, f"{path} is in no part of docs/architecture.md"
    wrong = sorted(m for m in imports(path) if part_of(m) not in ALLOWED[part] | {part})
    assert not wrong, f"{os.path.relpath(path, ROOT)} ({part}) imports {wrong}; {part} may import {sorted(ALLOWED[part])}"


def test_the_checker_sees_a_wrong_arrow(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from aloha_jax import eval as evaluation\nimport aloha_jax.train.trainer\nimport numpy\n")
    assert imports(str(bad)) == {"aloha_jax.eval", "aloha_jax.train.trainer"}
    assert {part_of(m) for m in imports(str(bad))} == {"aloha_jax.eval", "aloha_jax.train"}
    assert not {part_of(m) for m in imports(str(bad))} <= ALLOWED["aloha_jax.data"]  # data may import neither


def test_importing_envs_loads_nothing_of_aloha_jax():
    code = "import sys, envs; print(sorted(m for m in sys.modules if m.split('.')[0] in ('aloha_jax', 'experiments')))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


MAX_PARAMETERS = 8


def _long_signatures(source: str) -> list[str]:
    """Functions of `source` taking more than MAX_PARAMETERS parameters (self / cls aside, *args
    and **kwargs one each)."""
    long = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs if x.arg not in ("self", "cls")]
            if len(names) + (a.vararg is not None) + (a.kwarg is not None) > MAX_PARAMETERS:
                long.append(f"{node.name} (line {node.lineno})")
    return long


def test_no_library_function_takes_more_than_eight_parameters():
    """A longer signature is a spec dataclass with keyword-only fields (`eval.Grid`,
    `eval.RolloutSpec`, `eval.Episodes`)."""
    found = {}
    for base, _, files in os.walk(os.path.join(ROOT, "aloha_jax")):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(base, name)
                long = _long_signatures(open(path).read())
                if long:
                    found[os.path.relpath(path, ROOT)] = long
    assert not found, found
    assert _long_signatures("def f(a, b, c, d, e, f, g, h, *, i): pass") == ["f (line 1)"]  # the check can fail
