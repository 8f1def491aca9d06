"""The decoder interface and the open-loop / closed-loop decoders (see the package docstring)."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp

SampleFn = Callable[[jax.Array, int], jax.Array]


@dataclasses.dataclass(frozen=True)
class PairedWeak:
    """BID's weak sampler when the rollout can draw the strong and the weak candidates in one
    call (`rollout.RolloutSpec(stack_weak=True)`: the two parameter sets stacked and the sampler
    vmapped over them, one network pass over both sets instead of two). Called, it is the weak
    sampler; `both(rng_strong, rng_weak, n, **kw) -> (strong, weak)` returns what the strong and
    the weak sampler return for those keys, each [n, ...]."""

    weak: SampleFn
    both: Callable

    def __call__(self, rng, n, **kw):
        return self.weak(rng, n, **kw)


class Decoder:
    """Base: subclasses set `replan_every` (or override `needs_plan`) and implement init / plan / act."""

    replan_every: int = 1

    def needs_plan(self, dec_state, t: jax.Array) -> jax.Array:
        """Whether this episode plans before acting at step t (bool scalar). Fixed-rate decoders
        plan every `replan_every` steps; the gate decoder when its chunk of K_t actions is spent."""
        del dec_state
        return t % self.replan_every == 0

    def init(self, action_size: int, chunk_size: int) -> Any:
        raise NotImplementedError

    def traced(self) -> dict:
        """Entries of this decoder's state that the rollout may take as traced arguments (they
        replace the state's after `init`), so that decoders differing only in them share one
        compiled rollout: {state key: value}. {}: none."""
        return {}

    def static_form(self) -> "Decoder":
        """This decoder with its traced values set to a canonical one. Decoders whose static forms
        are equal share one compiled rollout (`evaluate.Evaluator`); compiling the fused loop of
        an ALOHA task takes about a minute on the GPU, far longer than 1000 episodes run."""
        return self

    def observe(self, dec_state, metrics: dict) -> Any:
        """The state after seeing the episode's env metrics ({name: scalar}, e.g. ALOHA's
        `stage`) of the step just taken (the reset's before the first step); the rollout calls it
        every step before `needs_plan`. Decoders that do not read the task's state ignore it."""
        del metrics
        return dec_state

    def plan(self, dec_state, sample_fn: SampleFn, rng: jax.Array, weak_fn: SampleFn | None = None):
        raise NotImplementedError

    def act(self, dec_state) -> tuple[jax.Array, Any]:
        raise NotImplementedError

    def chunk_view(self, dec_state) -> tuple[jax.Array, jax.Array]:
        """(chunk [P + chunk_size, A], index int32, P int32): the planned chunk the next `act`
        draws from, with the P >= 0 past steps it was predicted with, and the action's position in
        it (what envs.noise.ChunkNoise perturbs). Call before `act`."""
        raise NotImplementedError(f"{type(self).__name__} has no chunk_view; the chunk noise model needs it")


@dataclasses.dataclass(frozen=True)
class ChunkDecoder(Decoder):
    """A decoder that executes one stored chunk step by step and replaces it every
    `action_horizon` steps; subclasses decide in `plan` which chunk to store (via `_hold`).

    `past` (set by `decoding.make` from the policy's `past_steps`): the stored chunk is the
    policy's whole prediction, its first `past` steps before the step it was planned at (Diffusion
    Policy's t-1), as the reference's decoders and noise read it; execution starts after them."""

    action_horizon: int = 1
    past: int = 0

    def __post_init__(self):
        if self.action_horizon < 1:
            raise ValueError(f"action_horizon must be >= 1, got {self.action_horizon}")
        if self.past < 0:
            raise ValueError(f"past must be >= 0, got {self.past}")

    @property
    def replan_every(self) -> int:
        return self.action_horizon

    def init(self, action_size, chunk_size):
        if self.action_horizon > chunk_size:
            raise ValueError(f"action_horizon {self.action_horizon} exceeds the policy's chunk of {chunk_size}")
        return {"chunk": jnp.zeros((self.past + chunk_size, action_size)), "i": jnp.asarray(self.past, jnp.int32),
                "started": jnp.zeros((), bool)}

    def _past_kw(self) -> dict:
        """The sampler's keyword for whole predictions (past steps included) where there are any."""
        return {"with_past": True} if self.past else {}

    def _sample(self, sample_fn: SampleFn, rng: jax.Array, n: int, **kw):
        """n whole predictions [n, past + chunk_size, A] (the past steps where the policy has them)."""
        return sample_fn(rng, n, **kw, **self._past_kw())

    def _hold(self, chunk):
        """The state after a plan: execute `chunk` [past + chunk_size, A] from its first action
        after the past steps."""
        return {"chunk": chunk, "i": jnp.asarray(self.past, jnp.int32), "started": jnp.ones((), bool)}

    def act(self, dec_state):
        return dec_state["chunk"][dec_state["i"]], dict(dec_state, i=dec_state["i"] + 1)

    def chunk_view(self, dec_state):
        return dec_state["chunk"], dec_state["i"], jnp.asarray(self.past, jnp.int32)


@dataclasses.dataclass(frozen=True)
class _Counted(ChunkDecoder):
    """A chunk decoder whose state holds `k`, the number of a chunk's actions to run before the
    next plan (fixed for open loop, the policy's K_t for the gate): it plans when they are spent."""

    def needs_plan(self, dec_state, t):
        return ~dec_state["started"] | (dec_state["i"] - self.past >= dec_state["k"])


@dataclasses.dataclass(frozen=True)
class OpenLoop(_Counted):
    """Executes the first `action_horizon` actions of a chunk, then samples a new one
    (`action_horizon` 1 is vanilla closed loop: a fresh sample every step). The count lives in
    the state as `k` (traced), so one compiled rollout serves every action horizon: every
    episode starts at step 0 and replans on the same steps (t % k == 0), so the rollout's branch
    on "any episode plans" still runs the sampler once per chunk."""

    def init(self, action_size, chunk_size):
        return {**super().init(action_size, chunk_size), "k": jnp.asarray(self.action_horizon, jnp.int32)}

    def traced(self):
        return {"k": self.action_horizon}

    def static_form(self):
        return dataclasses.replace(self, action_horizon=1)

    def plan(self, dec_state, sample_fn, rng, weak_fn=None):
        return {**dec_state, **self._hold(self._sample(sample_fn, rng, 1)[0])}  # keeps k


@dataclasses.dataclass(frozen=True)
class Gate(_Counted):
    """Adaptive action chunking's gate (Wen et al. 2026): on each plan the policy returns a chunk
    and K_t (`sample_fn(rng, 1, return_chunk_size=True)`); the first K_t actions run open loop,
    then it replans. The paper's Ours-Frozen (K fixed, 25) is open loop at K: `make("frozen25")`."""

    @property
    def replan_every(self) -> int:  # only a lower bound on the interval; needs_plan decides
        return 1

    def init(self, action_size, chunk_size):
        return {**super().init(action_size, chunk_size), "k": jnp.zeros((), jnp.int32)}

    def plan(self, dec_state, sample_fn, rng, weak_fn=None):
        chunks, k = self._sample(sample_fn, rng, 1, return_chunk_size=True)
        chunk = chunks[0]
        return {**self._hold(chunk), "k": jnp.clip(k, 1, chunk.shape[0] - self.past).astype(jnp.int32)}


@dataclasses.dataclass(frozen=True)
class StageSchedule(Gate):
    """The gate with an oracle for K_t: on each plan it executes `lengths[stage]` actions of the
    chunk, where `stage` is the task's stage metric (env `metrics["stage"]`, ALOHA's 0..4) when
    the plan is made, and stages past the last entry take the last length
    (`make("stage_schedule:30-30-5-5")`). With the gate's action head and the stage known it
    bounds from above what a gate over those chunk lengths can do by choosing K_t from the
    stage. The lengths are traced state, so every schedule of one length shares a compiled
    rollout (a schedule search compiles once)."""

    lengths: tuple[int, ...] = ()

    def __post_init__(self):
        super().__post_init__()
        if not self.lengths or any(int(k) < 1 for k in self.lengths):
            raise ValueError(f"stage_schedule needs one chunk length >= 1 per stage, e.g. stage_schedule:30-30-5-5; "
                             f"got {self.lengths}")

    def init(self, action_size, chunk_size):
        if max(self.lengths) > chunk_size:
            raise ValueError(f"stage_schedule {self.lengths}: a length exceeds the policy's chunk of {chunk_size}")
        return {**super().init(action_size, chunk_size), "lengths": jnp.asarray(self.lengths, jnp.int32),
                "stage": jnp.zeros((), jnp.int32)}

    def traced(self):
        return {"lengths": tuple(self.lengths)}

    def static_form(self):
        return dataclasses.replace(self, lengths=(1,) * len(self.lengths))

    def observe(self, dec_state, metrics):
        if "stage" not in metrics:
            raise ValueError(f"stage_schedule needs a task with a stage metric (the ALOHA tasks); this one reports "
                             f"{sorted(metrics)}")
        return {**dec_state, "stage": metrics["stage"].astype(jnp.int32)}

    def plan(self, dec_state, sample_fn, rng, weak_fn=None):
        chunk = self._sample(sample_fn, rng, 1)[0]
        k = dec_state["lengths"][jnp.clip(dec_state["stage"], 0, len(self.lengths) - 1)]
        return {**dec_state, **self._hold(chunk), "k": k}
