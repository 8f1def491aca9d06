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


def make(env_name: str, env, demonstrator: str = "scripted"):
    """The expert for `env_name` (an `envs` name), bound to `env`; `demonstrator` (a LEVELS or,
    for Push-T, a PUSHT_LEVELS name) sets its variability."""
    if env_name not in _EXPERTS:
        raise ValueError(f"no expert for environment {env_name!r}; experts exist for: {sorted(_EXPERTS)}")
    return _EXPERTS[env_name](env, demonstrator=demonstrator)


__all__ = ["LEVELS", "PUSHT_LEVELS", "Demonstrator", "PushTDemonstrator", "FlipHandoverExpert", "InsertionExpert", "PushTExpert", "ScriptedAlohaExpert",
           "TransferCubeExpert", "TransportPlaceExpert", "make"]
