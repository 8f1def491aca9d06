"""The decoder interface and the open-loop / closed-loop decoders (see the package docstring)."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp

SampleFn = Callable[[jax.Array, int], jax.Array]


class Decoder:
    """Base: subclasses set `replan_every` and implement init / plan / act."""

    replan_every: int = 1

    def init(self, action_size: int, chunk_size: int) -> Any:
        raise NotImplementedError

    def plan(self, dec_state, sample_fn: SampleFn, rng: jax.Array, weak_fn: SampleFn | None = None):
        raise NotImplementedError

    def act(self, dec_state) -> tuple[jax.Array, Any]:
        raise NotImplementedError

    def step(self, dec_state, sample_fn: SampleFn, rng: jax.Array, t: jax.Array, weak_fn=None):
        """DESIGN.md's one-call form for a single episode at step t: plan if due, then act."""
        dec_state = jax.lax.cond(t % self.replan_every == 0,
                                 lambda s: self.plan(s, sample_fn, rng, weak_fn), lambda s: s, dec_state)
        return self.act(dec_state)


@dataclasses.dataclass(frozen=True)
class ChunkDecoder(Decoder):
    """A decoder that executes one stored chunk step by step and replaces it every
    `action_horizon` steps; subclasses decide in `plan` which chunk to store (via `_hold`)."""

    action_horizon: int = 1

    def __post_init__(self):
        if self.action_horizon < 1:
            raise ValueError(f"action_horizon must be >= 1, got {self.action_horizon}")

    @property
    def replan_every(self) -> int:
        return self.action_horizon

    def init(self, action_size, chunk_size):
        if self.action_horizon > chunk_size:
            raise ValueError(f"action_horizon {self.action_horizon} exceeds the policy's chunk of {chunk_size}")
        return {"chunk": jnp.zeros((chunk_size, action_size)), "i": jnp.zeros((), jnp.int32),
                "started": jnp.zeros((), bool)}

    @staticmethod
    def _hold(chunk):
        """The state after a plan: execute `chunk` [chunk_size, A] from its first action."""
        return {"chunk": chunk, "i": jnp.zeros((), jnp.int32), "started": jnp.ones((), bool)}

    def act(self, dec_state):
        return dec_state["chunk"][dec_state["i"]], dict(dec_state, i=dec_state["i"] + 1)


@dataclasses.dataclass(frozen=True)
class OpenLoop(ChunkDecoder):
    """Executes the first `action_horizon` actions of a chunk, then samples a new one
    (`action_horizon` 1 is vanilla closed loop: a fresh sample every step)."""

    def plan(self, dec_state, sample_fn, rng, weak_fn=None):
        return self._hold(sample_fn(rng, 1)[0])
