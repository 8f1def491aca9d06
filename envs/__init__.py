"""MJX environments behind one registry.

    env = envs.load("pusht", obs_type="state")   # keyword overrides of the task's default_config()
    envs.ALL_ENVS                                # names of every registered task
    envs.register("my_task", MyTask)             # a subclass of envs.base.Env
"""

from __future__ import annotations

from typing import Callable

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


def get_default_config(name: str):
    """A fresh copy of task `name`'s default config."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; valid names: {sorted(_REGISTRY)}")
    return _REGISTRY[name].default_config()


from envs.aloha import FlipHandover, Insertion, TransferCube, TransportPlace  # noqa: E402
from envs.pusht import PushT  # noqa: E402

register("pusht", PushT)
register("aloha_transfer_cube", TransferCube)
register("aloha_insertion", Insertion)
register("aloha_transport_place", TransportPlace)
register("aloha_flip_handover", FlipHandover)

__all__ = ["ALL_ENVS", "Env", "State", "get_default_config", "load", "register"]
