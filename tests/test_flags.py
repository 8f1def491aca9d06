"""One flag vocabulary across the scripts: a flag that several scripts have means the same in each
and has the same type and default, read from the scripts' own `flags.DEFINE_*` calls (no import:
two scripts' flags cannot live in one process)."""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for d in ("experiments", "benchmarks") for p in (ROOT / d).glob("*.py") if p.name != "__init__.py")

ANY = object()  # each script's own default (a benchmark's --out is its JSON file)
# name: (DEFINE_ kind, default) that every script with the flag agrees on. Absent (None) is the
# one sentinel: the help says what absence means (the run config's value, the task's length, ...).
SHARED = {
    "workdir": ("string", None),
    "out": ("string", ANY),
    "seed": ("integer", None),
    "batch_size": ("integer", None),
    "max_steps": ("integer", None),
    "step": ("integer", None),
    "progress": ("bool", True),
    "env_config": ("string", ""),
    "policy": ("string", None),
}
# one count of episodes; its default is each job's own size
EPISODES = "episodes"
RENAMED = {"num_episodes": "episodes", "output": "out", "outdir": "workdir", "out_dir": "workdir"}
# words the help of each shared flag uses, so that the same name carries one meaning
MEANING = {"workdir": "folder", "out": "file", "seed": "seed", "batch_size": "episodes", "episodes": "episodes",
           "env_config": "key=value"}


def _defines(path: pathlib.Path) -> dict[str, tuple[str, object, str]]:
    """{flag: (kind, default, help)} of the flags.DEFINE_* calls in one script."""
    found = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr.startswith("DEFINE_") and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "flags" and len(node.args) >= 2):
            continue
        name = ast.literal_eval(node.args[0])
        try:
            default = ast.literal_eval(node.args[1])
        except ValueError:
            default = "<expression>"
        help_text = node.args[-1] if len(node.args) >= 3 else next((k.value for k in node.keywords if k.arg == "help"),
                                                                   None)
        found[name] = (node.func.attr[len("DEFINE_"):], default, _text(help_text))
    return found


def _text(node) -> str:
    if node is None:
        return ""
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value for v in node.values if isinstance(v, ast.Constant))
    try:
        return str(ast.literal_eval(node))
    except ValueError:
        return ""


ALL = {p.relative_to(ROOT).as_posix(): _defines(p) for p in SCRIPTS}


def test_the_scripts_are_read():
    assert len(ALL) >= 15 and sum(len(f) for f in ALL.values()) >= 100
    assert ALL["experiments/generate_demos.py"]["episodes"][0] == "integer"


def test_the_sweep_config_speaks_the_same_vocabulary():
    """The sweep's entries (experiments/configs/sweep.py, set with --config.<entry>) that share a
    name with a flag have its type and default; its removed flags that copied policy fields
    are overrides of the policy's config now."""
    from ml_collections import config_dict

    from experiments.configs import sweep

    config = sweep.get_config()
    kinds = {"integer": int, "string": str, "bool": bool}
    for name, (kind, default) in SHARED.items():
        if name not in config or name == "policy":  # the run folder: required, checked by the sweep
            continue
        field = config.get_ref(name)
        assert field.get_type() is kinds[kind] and config[name] == default, (name, field.get_type(), config[name])
    assert config[EPISODES] >= 1 and isinstance(config[EPISODES], int)
    assert not {"dtype", "sampler", "inference_steps", "timestep_spacing", "temperature"} & set(config)
    assert isinstance(config.get_ref("seed"), config_dict.FieldReference)


@pytest.mark.parametrize("script", sorted(ALL))
def test_shared_flags_agree(script):
    for name, (kind, default, help_text) in ALL[script].items():
        assert name not in RENAMED, f"{script}: --{name} is --{RENAMED[name]} in every other script"
        if name in SHARED:
            want_kind, want_default = SHARED[name]
            assert kind == want_kind and (want_default is ANY or default == want_default), f"{script}: --{name} is {kind} = {default!r}, the others' " \
                                                    f"{SHARED[name]}"
        if name == EPISODES:
            assert kind == "integer", f"{script}: --episodes is a count of episodes; a list of batch sizes is --batches"
        if name in MEANING:
            assert MEANING[name] in help_text.lower(), f"{script}: --{name}'s help {help_text!r} does not say " \
                                                       f"'{MEANING[name]}'"


@pytest.mark.parametrize("script", sorted(ALL))
def test_scripts_that_roll_out_episodes_show_progress(script):
    """A script that simulates a count of episodes can be watched or silenced alike."""
    names = ALL[script]
    if EPISODES in names and script.startswith("experiments/") and not script.endswith("replay_gym_aloha.py"):
        assert "progress" in names, f"{script} has --episodes but no --progress"
