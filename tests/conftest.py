"""Shared fixtures: environments and their jitted functions are built once per session, because
an MJX compile costs seconds on the CPU."""

from __future__ import annotations

import functools
import getpass
import os
import tempfile

# One XLA compilation cache for the session's workers and the scripts the tests start as
# subprocesses (they inherit the environment): a program another test already compiled (the
# train script's evaluation, then the evaluate script's; a task's step in two processes) loads
# instead of compiling again, 10-30 s each on the CPU. Keyed by the program, so a stale entry is
# never used; set JAX_COMPILATION_CACHE_DIR to choose another place.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(tempfile.gettempdir(), f"aloha_jax_tests_xla_{getpass.getuser()}"))

# OpenGL renders (mujoco.Renderer, the camera tests' reference) go off-screen on the CPU; set
# before anything imports mujoco, which reads it then.
os.environ.setdefault("MUJOCO_GL", "osmesa")

from aloha_jax.utils import xla  # noqa: E402

xla.configure()  # the suite is an entry point: the XLA flags before the first computation

import jax  # noqa: E402  (after the cache setting, which jax reads on import)
import pytest  # noqa: E402

import envs  # noqa: E402


@functools.lru_cache(maxsize=None)
def jitted(name: str, **overrides):
    env = envs.load(name, **overrides)
    return env, jax.jit(env.reset), jax.jit(env.step)


@pytest.fixture(scope="session")
def pusht():
    """(env, reset, step) for Push-T with state observations."""
    return jitted("pusht")


@pytest.fixture(scope="session")
def pusht_reset_to(pusht):
    """Jitted `reset_to` of the same Push-T env."""
    return jax.jit(pusht[0].reset_to)


@pytest.fixture(scope="session")
def gym_pusht():
    """gym-pusht's reference env (pymunk), state observations."""
    import warnings

    warnings.filterwarnings("ignore")
    import gym_pusht  # noqa: F401
    import gymnasium as gym

    return gym.make("gym_pusht/PushT-v0", obs_type="state")


@pytest.fixture(scope="session")
def pusht_vmapped(pusht):
    """Jitted vmapped reset and step of the same Push-T env (one compile for every batch test)."""
    env = pusht[0]
    return jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEMO_FLAGS = ["--env=pusht", "--episodes=8", "--batch_size=8", "--seed=3"]


@pytest.fixture(scope="session")
def pusht_demo_run(tmp_path_factory):
    """A small real Push-T dataset made as a user makes one, by `experiments.generate_demos`
    (8 expert episodes at seed 3, state observations) -> (folder, the finished process)."""
    import subprocess
    import sys

    out = str(tmp_path_factory.mktemp("pusht_demos"))
    res = subprocess.run([sys.executable, "-m", "experiments.generate_demos", *DEMO_FLAGS, f"--workdir={out}"],
                         cwd=ROOT, env=dict(os.environ, JAX_PLATFORMS="cpu"), capture_output=True, text=True,
                         timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    return out, res


@pytest.fixture(scope="session")
def pusht_demo_dir(pusht_demo_run):
    return pusht_demo_run[0]


def fake_policy(**declared):
    """A stand-in carrying only what decoding.make reads of a policy: the capabilities
    aloha_jax.policies.base.Policy declares (defaults: ACT-like, no past steps, no head)."""
    import types

    base = dict(action_horizon=5, past_steps=0, stochastic=True, fixed_noise=False, sizes=())
    return types.SimpleNamespace(**{**base, **declared})


def expert_episodes(reset, step, act, init, seeds, num_steps: int) -> list[dict]:
    """The episodes `demos.make_rollout` collects for these episode seeds (the same keys), stepped
    on the host with the session's jitted reset / step and a jitted `act`, so a test of an expert
    compiles only the expert. -> per episode {"action" [T, A], "phase" [T] (if any), "state"
    (the last State), "success" (ever solved, never NaN)}."""
    import numpy as np

    out = []
    for seed in seeds:
        k_env, k_exp = jax.random.split(jax.random.PRNGKey(seed))
        state, es = reset(k_env), init(k_exp)
        actions, phases, solved, nan = [], [], False, False
        for _ in range(num_steps):
            action, es, phase = act(es, state)
            state = step(state, action)
            actions.append(np.asarray(action))
            phases.append(int(phase))
            solved |= bool(state.metrics["success"] > 0)
            nan |= bool(state.metrics["nan"] > 0)
        out.append({"action": np.stack(actions), "phase": np.asarray(phases), "state": state,
                    "success": solved and not nan})
    return out


# The ALOHA tasks' (env, reset, step), one fixture each. pytest-xdist (pyproject's addopts:
# --dist loadgroup) sends each group to one worker: a test that uses one of these fixtures (or
# is parametrised by an ALOHA task name, and so calls `jitted` for it) joins that task's group,
# wherever its file, so each task's reset / step compiles once (an MJX compile costs 10-30 s on
# the CPU); every other test stays with its file, whose module fixtures are then built once.
_ALOHA_FIXTURES = {"cube": "aloha_transfer_cube", "insertion": "aloha_insertion", "transport": "aloha_transport_place"}


@pytest.fixture(scope="session")
def cube():
    return jitted(_ALOHA_FIXTURES["cube"])


@pytest.fixture(scope="session")
def insertion():
    return jitted(_ALOHA_FIXTURES["insertion"])


@pytest.fixture(scope="session")
def transport():
    return jitted(_ALOHA_FIXTURES["transport"])


def _aloha_task(item) -> str | None:
    for name in item.fixturenames:
        if name in _ALOHA_FIXTURES:
            return _ALOHA_FIXTURES[name]
    for value in getattr(getattr(item, "callspec", None), "params", {}).values():
        value = value[0] if isinstance(value, tuple) else value
        if isinstance(value, str) and value.startswith("aloha_"):
            return value
    return None


def _group(item) -> str:
    """An ALOHA task's group; else the session dataset's (pusht_demo_dir, ~20 s of expert
    rollouts, built once per worker: its users share one); else the test's file."""
    if task := _aloha_task(item):
        return task
    return "pusht_demo_dir" if "pusht_demo_dir" in item.fixturenames else item.nodeid.split("::")[0]


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
