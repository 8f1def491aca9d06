"""Experts that generate demonstrations: jittable, batched with jax.vmap.

Interface: `es = expert.init(rng)`, `action, es = expert.act(es, env_state)`;
`expert.strategy(es)` is the per-episode strategy label, `expert.STRATEGIES` their names;
experts with phases also have `expert.phase(es)` (an index into `expert.PHASES`).
"""

from __future__ import annotations

from aloha_jax.experts.aloha import (FlipHandoverExpert, InsertionExpert, ScriptedAlohaExpert, TransferCubeExpert,
                                    TransportPlaceExpert)
from aloha_jax.experts.demonstrator import LEVELS, PUSHT_LEVELS, Demonstrator, PushTDemonstrator
from aloha_jax.experts.pusht import PushTExpert

_EXPERTS = {"pusht": PushTExpert, "aloha_transfer_cube": TransferCubeExpert,
            "aloha_insertion": InsertionExpert, "aloha_transport_place": TransportPlaceExpert,
            "aloha_flip_handover": FlipHandoverExpert}


def make(env_name: str, env, demonstrator: str = "scripted", overrides: dict | None = None):
    """The expert for `env_name` (an `envs` name), bound to `env`; `demonstrator` (a LEVELS or,
    for Push-T, a PUSHT_LEVELS name) sets its variability; `overrides` ({name: value}) replaces
    some of its `tunables`, for this expert only (the class keeps its defaults)."""
    expert = _expert_class(env_name)(env, demonstrator=demonstrator)
    valid = tunables(env_name)
    for key, value in (overrides or {}).items():
        if key not in valid:
            raise ValueError(f"unknown expert setting {key!r} for {env_name}; valid settings: {sorted(valid)}")
        setattr(expert, key, value)
    return expert


def tunables(expert) -> dict:
    """An expert's settings that `make`'s overrides may replace: the public lower-case class
    attributes that hold data (grasp heights, IK weights, planner margins), with their values.
    `expert`: an `envs` name (the defaults) or an expert (its current values)."""
    cls = _expert_class(expert) if isinstance(expert, str) else type(expert)
    names = {k for c in cls.__mro__ for k, v in vars(c).items()
             if k.islower() and not k.startswith("_") and isinstance(v, (int, float, tuple))}
    source = cls if isinstance(expert, str) else expert
    return {k: getattr(source, k) for k in sorted(names)}


def _expert_class(env_name: str):
    if env_name not in _EXPERTS:
        raise ValueError(f"no expert for environment {env_name!r}; experts exist for: {sorted(_EXPERTS)}")
    return _EXPERTS[env_name]


__all__ = ["LEVELS", "PUSHT_LEVELS", "Demonstrator", "PushTDemonstrator", "FlipHandoverExpert", "InsertionExpert", "PushTExpert", "ScriptedAlohaExpert",
           "TransferCubeExpert", "TransportPlaceExpert", "make", "tunables"]
