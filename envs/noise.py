"""Noise models for the decoding experiments: pure, jittable, usable inside a rollout scan.

ActionNoise (BID's environment noise): the executed action is the commanded one plus a
perturbation that accumulates *within the current chunk*. Each step the perturbation grows by
`factor * (a_t - a_{t-1})`, the step-to-step change of the commanded actions times a
per-dimension factor drawn from U[0.5, 1.5] with a random sign, redrawn every `redraw_every`
steps; it restarts from that one step's change when the decoder replans (`replanned=True`),
and is scaled by the noise level. So, as in the BID reference (`noise_cum` over the predicted
chunk, reset with each new prediction), a closed-loop decoder meets a one-step perturbation
and an open-loop one a drift that grows until its next replan. Level 0 leaves actions
untouched, so one compiled rollout serves every level.

    noise = ActionNoise(level=1.0)
    ns = noise.init(rng, action_size)
    executed, ns = noise.apply(ns, action, replanned=did_the_decoder_just_plan)

ChunkNoise (the BID reference code's `NoiseGenerator`, the default of `experiments.sweep`): on
each replan the perturbation is recomputed from the *planned chunk*: per dimension a factor
U[0.5, 1.5] with a random sign times the chunk's own step-to-step differences, blended with the
previous plan's per-position noise (`correlation` 0.9: 0.9 old + 0.1 new, so that the noise is
correlated across replans and, its signs being redrawn each plan, much weaker than one draw),
summed along the chunk and scaled by the level; the action executed from chunk position i gets
the sum up to i, counted from the prediction's past step as the reference does (`align`). It
reads the chunk through `Decoder.chunk_view`. ActionNoise above
(differences of the executed actions, no correlation) is far stronger: at level
1.0 it cut a Push-T Diffusion Policy's vanilla closed loop to 0.10 success, against 0.60 with
ChunkNoise and 0.80 without noise (results/bid_pusht/), so the sweep's comparison with the
reference uses ChunkNoise.

    noise = ChunkNoise()
    ns = noise.init(rng, action_size, chunk_size)
    executed, ns = noise.apply(ns, action, level, replanned, plan=decoder.chunk_view(dec_state))

InitPerturbation and ObsNoise are the adaptive-chunking paper's robustness tests: the objects'
initial pose moved, and Gaussian noise on what the policy observes.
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
    offset: jax.Array  # [action_size], perturbation accumulated since the last replan (before the level scale)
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

    uses_chunk = False  # apply() needs no plan view (see ChunkNoise)

    def init(self, rng: jax.Array, action_size: int, chunk_size: int | None = None) -> ActionNoiseState:
        del chunk_size
        rng, k = jax.random.split(rng)
        return ActionNoiseState(
            rng=rng,
            factor=_draw_factor(k, action_size),
            offset=jnp.zeros(action_size),
            prev_action=jnp.zeros(action_size),
            step=jnp.zeros((), jnp.int32),
            started=jnp.zeros((), bool),
        )

    def apply(self, ns: ActionNoiseState, action: jax.Array, level: jax.Array | float | None = None,
              replanned: jax.Array | bool = True, plan=None):
        """action: [action_size] commanded -> (executed [action_size], new state).

        `level` (traced) overrides `self.level`, so one jitted rollout can sweep noise levels.
        `replanned` (traced bool): the decoder drew a new chunk this step, so the accumulated
        perturbation restarts (the default suits a decoder that replans every step). `plan` is
        ignored (the interface of ChunkNoise).
        """
        level = self.level if level is None else level
        rng, k = jax.random.split(ns.rng)
        redraw = (ns.step % self.redraw_every == 0) & (ns.step > 0)
        factor = jnp.where(redraw, _draw_factor(k, action.shape[-1]), ns.factor)
        delta = jnp.where(ns.started, action - ns.prev_action, 0.0)
        offset = jnp.where(replanned, 0.0, ns.offset) + factor * delta
        executed = action + level * offset
        new = ActionNoiseState(rng=rng, factor=factor, offset=offset, prev_action=action,
                               step=ns.step + 1, started=jnp.ones((), bool))
        return executed, new


@struct.dataclass
class ChunkNoiseState:
    rng: jax.Array
    step_noise: jax.Array  # [chunk_size - 1, action_size], per chunk position, before the level scale
    started: jax.Array  # scalar bool: step_noise holds an earlier plan's noise


@dataclasses.dataclass(frozen=True)
class ChunkNoise:
    """The BID reference's action noise (see the module docstring): recomputed from each planned
    chunk, correlated across replans. State per episode: [view length - 1, action_size].

    As the reference places it along the chunk: the differences start at the prediction's past
    step, so the action for step t gets factor * (a_t - a_{t-1}) and each later one the sum up
    to its own step. A chunk without past steps (ACT, temporal ensembling) has no a_{t-1}: there
    the action at step t gets the sum up to a_{t+1} - a_t, one step ahead."""

    level: float = 0.0
    correlation: float = 0.9
    uses_chunk = True  # the rollout passes `plan=decoder.chunk_view(dec_state)` to apply()

    def init(self, rng: jax.Array, action_size: int, chunk_size: int | None = None) -> ChunkNoiseState:
        """chunk_size: the length of the decoder's `chunk_view` chunk (past steps included). A
        chunk of one action has no differences to draw from, so it is executed without noise."""
        if chunk_size is None or chunk_size < 1:
            raise ValueError(f"ChunkNoise needs the policy's chunk size (>= 1), got {chunk_size}")
        return ChunkNoiseState(rng=rng, step_noise=jnp.zeros((chunk_size - 1, action_size)),
                               started=jnp.zeros((), bool))

    def apply(self, ns: ChunkNoiseState, action: jax.Array, level: jax.Array | float | None = None,
              replanned: jax.Array | bool = True, plan=None):
        """action [A] commanded; plan = (chunk [H, A], index, start): the chunk the action comes
        from, its position in it and the chunk's first executed position (its past steps;
        `Decoder.chunk_view` before `act`) -> (executed [A], new state). On a replan the
        per-position noise becomes factor * diff(chunk) [H - 1, A] (the first plan) or
        correlation * old + (1 - correlation) * that; with C[k] the sum of its first k rows, the
        executed action gets level * C[index] where the chunk has past steps (start > 0), else
        level * (C[index + 1] - C[start]) (positions past the end reuse the last)."""
        if plan is None:
            raise ValueError("ChunkNoise.apply needs plan=(chunk, index, start) from the decoder's chunk_view")
        chunk, index, start = plan
        level = self.level if level is None else level
        rng, k = jax.random.split(ns.rng)
        fresh = _draw_factor(k, action.shape[-1]) * (chunk[1:] - chunk[:-1])
        blended = jnp.where(ns.started, self.correlation * ns.step_noise + (1.0 - self.correlation) * fresh, fresh)
        step_noise = jnp.where(replanned, blended, ns.step_noise)
        c = jnp.concatenate([jnp.zeros((1, step_noise.shape[1])), jnp.cumsum(step_noise, axis=0)])  # c[k]: first k rows
        ahead = c[jnp.minimum(index + 1, c.shape[0] - 1)] - c[start]
        offset = jnp.where(start > 0, c[index], ahead)
        executed = action + level * offset
        new = ChunkNoiseState(rng=jnp.where(replanned, rng, ns.rng), step_noise=step_noise,
                              started=ns.started | replanned)
        return executed, new


NOISE_MODELS = {"chunk": ChunkNoise, "step": ActionNoise}


def make_action_noise(name: str):
    """'chunk' (the BID reference's, ChunkNoise) or 'step' (ActionNoise) at level 0 (the
    rollout passes the level); a one-line error names the valid models."""
    if name not in NOISE_MODELS:
        raise ValueError(f"unknown noise model {name!r}; valid: {sorted(NOISE_MODELS)}")
    return NOISE_MODELS[name]()


@dataclasses.dataclass(frozen=True)
class InitPerturbation:
    """Robustness test of the adaptive-chunking paper (Table 4): the objects' initial pose is moved
    by up to `max_shift` (env position units: ALOHA metres, Push-T pixels) in a uniformly drawn
    direction and turned by up to `max_yaw_deg` about the vertical, after the task's own
    randomisation. Needs `env.perturb_init(init_state, dxy [2], dyaw) -> init_state`."""

    max_shift: float = 0.0
    max_yaw_deg: float = 0.0

    def apply(self, env, rng: jax.Array, init_state: jax.Array) -> jax.Array:
        if not hasattr(env, "perturb_init"):  # wrappers forward attributes to the task
            raise ValueError(f"{type(env).__name__} has no perturb_init: initial-pose perturbation is not defined for it")
        k1, k2, k3 = jax.random.split(rng, 3)
        r = self.max_shift * jnp.sqrt(jax.random.uniform(k1))  # uniform over the disc
        phi = jax.random.uniform(k2, minval=-jnp.pi, maxval=jnp.pi)
        dyaw = jnp.deg2rad(self.max_yaw_deg) * jax.random.uniform(k3, minval=-1.0, maxval=1.0)
        return env.perturb_init(init_state, r * jnp.stack([jnp.cos(phi), jnp.sin(phi)]), dyaw)


@dataclasses.dataclass(frozen=True)
class ObsNoise:
    """Gaussian observation noise (the paper's Table 4): N(0, std^2) added to every non-image
    observation leaf the policy sees (env units); the env's own state is untouched."""

    std: float = 0.0

    def apply(self, rng: jax.Array, obs):
        leaves, tree = jax.tree.flatten(obs)
        keys = jax.random.split(rng, len(leaves))
        noisy = [x if x.dtype == jnp.uint8 else x + self.std * jax.random.normal(k, x.shape, x.dtype)
                 for x, k in zip(leaves, keys)]
        return jax.tree.unflatten(tree, noisy)
