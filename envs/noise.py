"""Noise models for the decoding experiments: pure, jittable, usable inside a rollout scan.

ActionNoise (BID's environment noise): the executed action is the commanded one plus an
accumulated perturbation. Each step the perturbation grows by `factor * (a_t - a_{t-1})`, the
step-to-step change of the commanded actions times a per-dimension factor drawn from
U[0.5, 1.5] with a random sign, redrawn every `redraw_every` steps, and the sum is scaled by the
noise level. Level 0 leaves actions untouched, so one compiled rollout serves every level.

    noise = ActionNoise(level=1.0)
    ns = noise.init(rng, action_size)
    executed, ns = noise.apply(ns, action)

BlockDrift (BID's "dynamic" setting): after every env step the pushed object is displaced by
(p, p) px: `state = BlockDrift(p).apply(env, state)`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ActionNoiseState:
    rng: jax.Array
    factor: jax.Array  # [action_size], |factor| in [0.5, 1.5], random sign
    offset: jax.Array  # [action_size], accumulated perturbation (before the level scale)
    prev_action: jax.Array  # [action_size], last commanded action
    step: jax.Array  # scalar int32
    started: jax.Array  # scalar bool: prev_action is meaningful


def _draw_factor(rng, action_size):
    k1, k2 = jax.random.split(rng)
    mag = jax.random.uniform(k1, (action_size,), minval=0.5, maxval=1.5)
    sign = jnp.where(jax.random.bernoulli(k2, 0.5, (action_size,)), 1.0, -1.0)
    return mag * sign


@dataclasses.dataclass(frozen=True)
class ActionNoise:
    level: float = 0.0
    redraw_every: int = 5
    low: float | None = None  # optional clip of the executed action (e.g. 0 and 512 for Push-T)
    high: float | None = None

    def init(self, rng: jax.Array, action_size: int) -> ActionNoiseState:
        rng, k = jax.random.split(rng)
        return ActionNoiseState(
            rng=rng,
            factor=_draw_factor(k, action_size),
            offset=jnp.zeros(action_size),
            prev_action=jnp.zeros(action_size),
            step=jnp.zeros((), jnp.int32),
            started=jnp.zeros((), bool),
        )

    def apply(self, ns: ActionNoiseState, action: jax.Array, level: jax.Array | float | None = None):
        """action: [action_size] commanded -> (executed [action_size], new state).

        `level` (traced) overrides `self.level`, so one jitted rollout can sweep noise levels.
        """
        level = self.level if level is None else level
        rng, k = jax.random.split(ns.rng)
        redraw = (ns.step % self.redraw_every == 0) & (ns.step > 0)
        factor = jnp.where(redraw, _draw_factor(k, action.shape[-1]), ns.factor)
        delta = jnp.where(ns.started, action - ns.prev_action, 0.0)
        offset = ns.offset + factor * delta
        executed = action + level * offset
        if self.low is not None or self.high is not None:
            executed = jnp.clip(executed, self.low, self.high)
        new = ActionNoiseState(rng=rng, factor=factor, offset=offset, prev_action=action,
                               step=ns.step + 1, started=jnp.ones((), bool))
        return executed, new


@dataclasses.dataclass(frozen=True)
class BlockDrift:
    """Displaces the object by (p, p) px after every step; needs `env.displace_block`."""

    p: float = 0.0

    def apply(self, env, state, p: jax.Array | float | None = None):
        p = self.p if p is None else p
        delta = jnp.full((2,), 1.0) * p
        return env.displace_block(state, delta)
