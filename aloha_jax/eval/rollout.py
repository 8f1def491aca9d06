"""The fused episode loop: decoder -> (noise model) -> env.step for E episodes in one jit.

`lax.scan` runs over the T control steps; inside, every per-episode function is vmapped over the
episode axis, which callers shard over devices by placing the episode keys with a
`NamedSharding(mesh, P("batch"))`. Sampling is a `lax.cond` on whether any episode needs a plan
(`decoder.needs_plan`; for fixed-rate decoders the same for every episode), so an open-loop
decoder runs the policy once per chunk; the planned state replaces the old one only in the
episodes that asked for it (the adaptive gate's K_t differs per episode).

Episodes whose env says `done` (Push-T: solved; any task: physics NaN) stop changing: their
state is frozen by a select, so their outcome is the one they reached.

Outputs per episode: success (ever solved), max_reward, max of every env metric (e.g. coverage,
stage), steps_to_success (T when never), nan (physics blew up: a failure, counted), and with
`record=True` the executed actions [T, A], the env's `state_vector` [T, S], the reward [T] and,
for decoders that keep a chunk size `k` (the adaptive gate, open loop), the K in force at each
step [T].
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import chex
import jax
import jax.numpy as jnp
import numpy as np

from aloha_jax.decoding.base import PairedWeak

# fold_in indices of the per-episode key streams (fixed: the episodes of a seed never change)
_RESET, _NOISE, _LOOP, _PERTURB, _OBS = 0, 2, 3, 7, 11


def _where(mask, new, old):
    """Per-episode select over pytrees whose leaves have a leading episode axis."""
    def sel(n, o):
        m = mask.reshape(mask.shape + (1,) * (n.ndim - 1))
        return jnp.where(m, n, o)
    return jax.tree.map(sel, new, old)


def _fold(keys: jax.Array, i) -> jax.Array:
    """[E, 2] keys -> each folded with i."""
    return jax.vmap(lambda k: jax.random.fold_in(k, i))(keys)


def with_magnitudes(models: dict, robust: dict) -> dict:
    """models {name: robustness model (a dataclass of magnitudes) or None}, robust {name: {field:
    value}} -> models with those fields replaced (values may be traced). A ValueError names what
    `robust` asks of a model that is absent or a field it does not have."""
    out = dict(models)
    for name, values in robust.items():
        if models.get(name) is None:
            raise ValueError(f"robustness magnitudes for '{name}', but the rollout was built without it; "
                             f"built with: {sorted(k for k, m in models.items() if m is not None)}")
        fields = {f.name for f in dataclasses.fields(models[name])}
        unknown = sorted(set(values) - fields)
        if unknown:
            raise ValueError(f"{type(models[name]).__name__} has no field {unknown}; valid: {sorted(fields)}")
        out[name] = dataclasses.replace(models[name], **values)
    return out


def reset_episodes(env, keys: jax.Array, init=None, init_perturbation=None):
    """keys [E, 2], init (optional) [E, init_state_size] -> the E initial states: the task's
    randomisation (or `init`), then the objects moved by `init_perturbation` (optional)."""
    k_reset = _fold(keys, _RESET)
    state = jax.vmap(env.reset)(k_reset) if init is None else jax.vmap(env.reset_to)(k_reset, init)
    if init_perturbation is None:
        return state
    moved = jax.vmap(lambda k, s: init_perturbation.apply(env, k, s))(_fold(k_reset, _PERTURB), state.info["init_state"])
    return jax.vmap(env.reset_to)(k_reset, moved)


def init_decoder(decoder, episodes: int, action_size: int, chunk_size: int, dec_args=None):
    """The decoder state of every episode [E, ...], with the entries `dec_args` names replaced
    (traced; see `Decoder.traced`)."""
    dec = jax.vmap(lambda _: decoder.init(action_size, chunk_size))(jnp.arange(episodes))
    if not dec_args:
        return dec
    unknown = sorted(set(dec_args) - set(decoder.traced()))
    if unknown:
        raise ValueError(f"dec_args {unknown} are not traced by {type(decoder).__name__}; "
                         f"valid: {sorted(decoder.traced())}")
    return {**dec, **{k: jnp.broadcast_to(jnp.asarray(v, dec[k].dtype), dec[k].shape) for k, v in dec_args.items()}}


def init_outcome(metrics: dict, episodes: int, num_steps: int) -> dict:
    """The running per-episode outcome [E] before the first step."""
    zero = jnp.zeros((episodes,), jnp.float32)
    return {"success": zero, "max_reward": jnp.full((episodes,), -jnp.inf), "nan": zero,
            "steps_to_success": jnp.full((episodes,), num_steps, jnp.int32),
            "metrics": jax.tree.map(lambda m: jnp.full((episodes,), -jnp.inf), metrics)}


def update_outcome(acc: dict, state, t: jax.Array) -> dict:
    """The outcome after step t (0-based) left the episodes in `state`."""
    solved = state.metrics["success"] > 0.5
    return {"success": jnp.maximum(acc["success"], solved.astype(jnp.float32)),
            "max_reward": jnp.maximum(acc["max_reward"], state.reward),
            "nan": jnp.maximum(acc["nan"], state.metrics.get("nan", jnp.zeros_like(acc["nan"]))),
            "steps_to_success": jnp.where(solved & (acc["success"] < 0.5), t + 1, acc["steps_to_success"]),
            "metrics": jax.tree.map(jnp.maximum, acc["metrics"], state.metrics)}


def finish_outcome(acc: dict) -> dict:
    """The outcome as results: metric maxima as `max_<metric>`, NaN episodes failed."""
    result = {k: v for k, v in acc.items() if k != "metrics"}
    result.update({f"max_{k}": v for k, v in acc["metrics"].items()
                   if k not in ("success", "nan") and f"max_{k}" not in result and not k.startswith("max_")})
    # A NaN episode is a failure whatever its metrics said before.
    result["success"] = jnp.where(result["nan"] > 0, 0.0, result["success"])
    return result


def stackable(policy, weak_policy) -> bool:
    """Whether `weak_policy` computes what `policy` computes from its own parameters (same class,
    config and normaliser), so that its parameters can be stacked with the strong ones and run
    through the strong policy's sampler."""
    if type(policy) is not type(weak_policy) or policy.config.to_dict() != weak_policy.config.to_dict():
        return False
    a, b = policy.normalizer.stats, weak_policy.normalizer.stats
    return jax.tree.structure(a) == jax.tree.structure(b) and all(
        np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def make_planner(policy, decoder, weak_policy=None, stack_weak: bool = False) -> Callable:
    """-> `plan(params, weak_params, dec [E, ...], hist [E, obs_horizon, ...], keys [E, 2]) ->
    dec`: every episode's decoder plans from its observation history (`make_rollout`'s
    planning step; `stack_weak` as there)."""
    def plan(params, weak_params, dec, hist, step_keys):
        both_params = jax.tree.map(lambda a, b: jnp.stack([a, b]), params, weak_params) if stack_weak else None

        def one(d, h, k):
            strong = lambda rng, n, **kw: policy.sample_chunk(params, h, rng, n, **kw)
            weak = None if weak_policy is None else (
                lambda rng, n, **kw: weak_policy.sample_chunk(weak_params, h, rng, n, **kw))
            if stack_weak:
                def both(rng_s, rng_w, n, **kw):
                    out = jax.vmap(lambda p, r: policy.sample_chunk(p, h, r, n, **kw))(both_params,
                                                                                   jnp.stack([rng_s, rng_w]))
                    return out[0], out[1]
                weak = PairedWeak(weak, both)
            return decoder.plan(d, strong, k, weak)
        return jax.vmap(one)(dec, hist, step_keys)
    return plan


@dataclasses.dataclass(frozen=True, kw_only=True)
class RolloutSpec:
    """What one compiled rollout is built for, beside its env, policy and decoder.

    num_steps: control steps per episode; noise: optional `envs.noise.ChunkNoise` / `ActionNoise`
    (its level is the traced `noise_level` argument of `run`, so one compiled rollout serves a
    whole noise sweep; ChunkNoise reads the decoder's `chunk_view`); record: also return each
    episode's trajectory; weak_policy: BID's weak policy; init_perturbation: optional
    `envs.noise.InitPerturbation` (objects moved after the task's own randomisation); obs_noise:
    optional `envs.noise.ObsNoise` on what the policy sees; on_step: optional host function called
    with the number of steps done every `every` steps (`jax.debug.callback`: progress from inside
    the jit; it changes no value, and with several devices it may be called once per device);
    stack_weak: draw BID's strong and weak candidates in one sampler call over the two parameter
    sets stacked (`decoding.PairedWeak`; the weak policy must be `stackable`), the same draws as
    two calls."""

    num_steps: int
    noise: Any = None
    record: bool = False
    weak_policy: Any = None
    init_perturbation: Any = None
    obs_noise: Any = None
    on_step: Callable[[jax.Array], None] | None = None
    every: int = 0
    stack_weak: bool = False

    def __post_init__(self):
        if self.num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {self.num_steps}")


@dataclasses.dataclass(frozen=True)
class _Loop:
    """What every step of one call of a rollout reads: the parts it was built from and the
    call's arguments (traced ones included)."""

    env: Any
    policy: Any
    decoder: Any
    spec: RolloutSpec
    plan: Callable  # (dec [E, ...], hist, step keys [E, 2]) -> dec, the call's parameters bound
    keys: jax.Array  # [E, 2] the episodes' keys
    noise_level: jax.Array
    obs_noise: Any  # the call's ObsNoise (traced magnitudes) or None


def _observe(loop: _Loop, obs, t):
    """What the policy sees after step t (t = -1: the reset): `obs` [E, ...] with the
    observation noise of each episode's stream."""
    if loop.obs_noise is None:
        return obs
    return jax.vmap(loop.obs_noise.apply)(_fold(_fold(loop.keys, _OBS), t + 1), obs)


def _step(loop: _Loop, carry: tuple, t: jax.Array) -> tuple:
    """One control step of every episode: observe the task's metrics, plan where asked, act,
    add the action noise, step the env (finished episodes stay as they are), extend the
    observation history and the outcome. -> (carry, the step's record or None)."""
    env, decoder, spec = loop.env, loop.decoder, loop.spec
    state, hist, dec, ns, acc = carry
    step_keys = _fold(_fold(loop.keys, _LOOP), t)
    dec = jax.vmap(decoder.observe)(dec, state.metrics)  # e.g. the task's stage, for stage_schedule
    # Episodes that need a plan get one; the sampler runs only on steps where any does.
    need = jax.vmap(lambda d: decoder.needs_plan(d, t))(dec)
    dec = jax.lax.cond(jnp.any(need), lambda d: _where(need, loop.plan(d, hist, step_keys), d), lambda d: d, dec)
    view = jax.vmap(decoder.chunk_view)(dec) if _uses_chunk(spec.noise) else None
    action, dec = jax.vmap(decoder.act)(dec)
    executed = action
    if spec.noise is not None:
        executed, ns = jax.vmap(lambda s, a, r, v: spec.noise.apply(s, a, loop.noise_level, r, plan=v))(
            ns, action, need, view)
    state = _where(state.done < 0.5, jax.vmap(env.step)(state, executed), state)  # finished ones stay
    hist = jax.tree.map(lambda h, o: jnp.concatenate([h[:, 1:], o[:, None]], axis=1), hist,
                        _observe(loop, state.obs, t))
    acc = update_outcome(acc, state, t)
    if spec.on_step is not None and spec.every > 0:
        jax.lax.cond((t + 1) % spec.every == 0, lambda: jax.debug.callback(spec.on_step, t + 1), lambda: None)
    out = None
    if spec.record:
        out = {"action": executed, "state": jax.vmap(env.state_vector)(state.data), "reward": state.reward}
        if isinstance(dec, dict) and "k" in dec:
            out["chunk_size"] = dec["k"]
    return (state, hist, dec, ns, acc), out


def _uses_chunk(noise) -> bool:
    return getattr(noise, "uses_chunk", False)


def _start(loop: _Loop, init, init_perturbation, dec_args) -> tuple:
    """The carry before the first step: reset states, observation histories (the first
    observation repeated), decoder and noise states, the empty outcome."""
    e, spec = loop.keys.shape[0], loop.spec
    if init is not None:
        chex.assert_shape(init, (e, None))
    state = reset_episodes(loop.env, loop.keys, init, init_perturbation)
    hist = jax.tree.map(lambda o: jnp.repeat(o[:, None], loop.policy.obs_horizon, axis=1), _observe(loop, state.obs, -1))
    dec = init_decoder(loop.decoder, e, loop.env.action_size, loop.policy.chunk_size, dec_args)
    view_len = (jax.vmap(loop.decoder.chunk_view)(dec)[0].shape[1] if _uses_chunk(spec.noise)
                else loop.policy.chunk_size)
    ns = None if spec.noise is None else jax.vmap(lambda k: spec.noise.init(k, loop.env.action_size, view_len))(
        _fold(loop.keys, _NOISE))
    return state, hist, dec, ns, init_outcome(state.metrics, e, spec.num_steps)


def make_rollout(env, policy, decoder, spec: RolloutSpec) -> Callable:
    """Returns `run(params, keys [E, 2], noise_level, weak_params, init, dec_args, robust) -> dict
    of [E] (and [E, T, ...]) arrays`; `init` [E, env.init_state_size] (optional) starts episode e
    from that initial object state (e.g. a dataset's `initial_state`, to compare train and fresh
    resets) instead of the task's randomisation; `dec_args` (optional, `decoder.traced()` of a
    decoder whose `static_form()` is this one's) replaces those entries of every episode's
    decoder state, traced, so one compiled rollout serves e.g. every open-loop action horizon;
    `robust` (optional, {"init_perturbation": {field: value}, "obs_noise": {...}}) replaces the
    magnitudes of the robustness models of `spec`, traced, so one compiled rollout serves every
    robustness setting (magnitude 0 leaves the episode as without the model).

    env: an `envs` task (unbatched contract); policy: `aloha_jax.policies` Policy; decoder: an
    `aloha_jax.decoding` Decoder; spec: `RolloutSpec`.
    """
    if spec.stack_weak and (spec.weak_policy is None or not stackable(policy, spec.weak_policy)):
        raise ValueError("stack_weak needs a weak policy with the strong one's class, config and normaliser "
                         "(an earlier checkpoint of the same run)")
    models = {"init_perturbation": spec.init_perturbation, "obs_noise": spec.obs_noise}
    planner = make_planner(policy, decoder, spec.weak_policy, spec.stack_weak)

    def run(params, keys, noise_level=0.0, weak_params=None, init=None, dec_args=None, robust=None):
        chex.assert_shape(keys, (None, 2))
        traced = with_magnitudes(models, robust or {})
        plan = lambda dec, hist, step_keys: planner(params, weak_params, dec, hist, step_keys)
        loop = _Loop(env, policy, decoder, spec, plan, keys, noise_level, traced["obs_noise"])
        carry = _start(loop, init, traced["init_perturbation"], dec_args)
        (_, _, _, _, acc), traj = jax.lax.scan(functools.partial(_step, loop), carry, jnp.arange(spec.num_steps))
        result = finish_outcome(acc)
        if spec.record:
            result.update({k: jnp.swapaxes(v, 0, 1) for k, v in traj.items()})
        return result

    return run
