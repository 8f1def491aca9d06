"""MJX environments behind one registry.

    env = envs.load("pusht", obs_type="state")   # keyword overrides of the task's default_config()
    envs.ALL_ENVS                                # names of every registered task
    envs.register("my_task", MyTask)             # a subclass of envs.base.Env
"""

from __future__ import annotations

from typing import Callable

import aloha_jax  # noqa: F401  (first: the XLA:CPU flag it sets for MJX's batched factorisations)
from envs.base import Env, State

_REGISTRY: dict[str, Callable[..., Env]] = {}
ALL_ENVS: list[str] = []


def register(name: str, env_class: Callable[..., Env]) -> None:
    """Makes `envs.load(name, ...)` build `env_class(**overrides)`."""
    if name in _REGISTRY:
        raise ValueError(f"environment {name!r} is already registered")
    _REGISTRY[name] = env_class
    ALL_ENVS.append(name)


def load(name: str, **overrides) -> Env:
    """Builds the task `name`; unknown names or override keys raise ValueError."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; valid names: {sorted(_REGISTRY)}")
    return _REGISTRY[name](**overrides)


def parse_overrides(name: str, text: str) -> dict:
    """Parses "key=value;key=value" into overrides for task `name`, each value cast to the type of
    the default config's entry; unknown keys or unparsable values raise ValueError."""
    from aloha_jax import overrides

    return overrides.parse(get_default_config(name), text, name)


def get_default_config(name: str):
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; valid names: {sorted(_REGISTRY)}")
    return _REGISTRY[name].default_config()


from envs.aloha import Insertion, TransferCube, TransportPlace  # noqa: E402
from envs.pusht import PushT  # noqa: E402

register("pusht", PushT)
register("aloha_transfer_cube", TransferCube)
register("aloha_insertion", Insertion)
register("aloha_transport_place", TransportPlace)

__all__ = ["ALL_ENVS", "Env", "State", "get_default_config", "load", "parse_overrides", "register"]
