"""The fused episode loop: decoder -> (noise model) -> env.step for E episodes in one jit.

`lax.scan` runs over the T control steps; inside, every per-episode function is vmapped over the
episode axis, which callers shard over devices by placing the episode keys with a
`NamedSharding(mesh, P("batch"))`. Sampling is a `lax.cond` on whether any episode needs a plan
(`decoder.needs_plan`; for fixed-rate decoders the same for every episode), so an open-loop
decoder runs the policy once per chunk; the planned state replaces the
old one only in the episodes that asked for it (the adaptive gate's K_t differs per episode).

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
from typing import Any, Callable

import jax
import jax.numpy as jnp


def _where(mask, new, old):
    """Per-episode select over pytrees whose leaves have a leading episode axis."""
    def sel(n, o):
        m = mask.reshape(mask.shape + (1,) * (n.ndim - 1))
        return jnp.where(m, n, o)
    return jax.tree.map(sel, new, old)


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


def make_rollout(env, policy, decoder, num_steps: int, noise=None, record: bool = False,
                 weak_policy=None, init_perturbation=None, obs_noise=None) -> Callable:
    """Returns `run(params, keys [E, 2], noise_level, weak_params, init, dec_args, robust) -> dict
    of [E] (and [E, T, ...]) arrays`; `init` [E, env.init_state_size] (optional) starts episode e
    from that initial object state (e.g. a dataset's `initial_state`, to compare train and fresh
    resets) instead of the task's randomisation; `dec_args` (optional, `decoder.traced()` of a
    decoder whose `static_form()` is this one's) replaces those entries of every episode's
    decoder state, traced, so one compiled rollout serves e.g. every open-loop action horizon;
    `robust` (optional, {"init_perturbation": {field: value}, "obs_noise": {...}}) replaces the
    magnitudes of the robustness models given here, traced, so one compiled rollout serves every
    robustness setting (magnitude 0 leaves the episode as without the model).

    env: an `envs` task (unbatched contract); policy: `aloha_jax.policies` Policy; decoder: an
    `aloha_jax.decoding` Decoder; noise: optional `envs.noise.ChunkNoise` / `ActionNoise` (its
    level is the traced `noise_level` argument, so one compiled rollout serves a whole noise
    sweep; ChunkNoise reads the decoder's `chunk_view`);
    init_perturbation: optional `envs.noise.InitPerturbation` (objects moved after the task's own
    randomisation); obs_noise: optional `envs.noise.ObsNoise` on what the policy sees.
    """
    to = policy.obs_horizon
    a_size = env.action_size

    models = {"init_perturbation": init_perturbation, "obs_noise": obs_noise}

    def run(params, keys, noise_level=0.0, weak_params=None, init=None, dec_args=None, robust=None):
        e = keys.shape[0]
        traced = with_magnitudes(models, robust or {})
        init_pert, obs_pert = traced["init_perturbation"], traced["obs_noise"]
        k_reset, k_dec, k_noise, k_loop = (jax.vmap(lambda k, i=i: jax.random.fold_in(k, i))(keys)
                                           for i in range(4))
        state = jax.vmap(env.reset)(k_reset) if init is None else jax.vmap(env.reset_to)(k_reset, init)
        if init_pert is not None:
            k_pert = jax.vmap(lambda k: jax.random.fold_in(k, 7))(k_reset)
            init = jax.vmap(lambda k, s: init_pert.apply(env, k, s))(k_pert, state.info["init_state"])
            state = jax.vmap(env.reset_to)(k_reset, init)

        def observe(obs, t):  # what the policy sees after step t (t = -1: the reset; keys disjoint from the loop's)
            if obs_pert is None:
                return obs
            k_obs = jax.vmap(lambda k: jax.random.fold_in(jax.random.fold_in(k, 11), t + 1))(keys)
            return jax.vmap(obs_pert.apply)(k_obs, obs)

        hist = jax.tree.map(lambda o: jnp.repeat(o[:, None], to, axis=1), observe(state.obs, -1))
        dec = jax.vmap(lambda _: decoder.init(a_size, policy.chunk_size))(jnp.arange(e))
        if dec_args:
            unknown = sorted(set(dec_args) - set(decoder.traced()))
            if unknown:
                raise ValueError(f"dec_args {unknown} are not traced by {type(decoder).__name__}; "
                                 f"valid: {sorted(decoder.traced())}")
            dec = {**dec, **{k: jnp.broadcast_to(jnp.asarray(v, dec[k].dtype), dec[k].shape)
                             for k, v in dec_args.items()}}
        ns = jax.vmap(lambda k: noise.init(k, a_size, policy.chunk_size))(k_noise) if noise is not None else None
        zero = jnp.zeros((e,), jnp.float32)
        acc = {
            "success": zero, "max_reward": jnp.full((e,), -jnp.inf), "nan": zero,
            "steps_to_success": jnp.full((e,), num_steps, jnp.int32),
            "metrics": jax.tree.map(lambda m: jnp.full((e,), -jnp.inf), state.metrics),
        }

        def body(carry, t):
            state, hist, dec, ns, acc = carry
            step_keys = jax.vmap(lambda k: jax.random.fold_in(k, t))(k_loop)

            def plan(dec):
                def one(d, h, k):
                    strong = lambda rng, n, **kw: policy.sample_chunk(params, h, rng, n, **kw)
                    weak = None
                    if weak_policy is not None:
                        weak = lambda rng, n, **kw: weak_policy.sample_chunk(weak_params, h, rng, n, **kw)
                    return decoder.plan(d, strong, k, weak)
                return jax.vmap(one)(dec, hist, step_keys)

            # Episodes that need a plan get one; the sampler runs only on steps where any does
            # (for fixed-rate decoders all episodes agree, so this is a plain branch on t).
            need = jax.vmap(lambda d: decoder.needs_plan(d, t))(dec)
            dec = jax.lax.cond(jnp.any(need), lambda d: _where(need, plan(d), d), lambda d: d, dec)
            view = jax.vmap(decoder.chunk_view)(dec) if getattr(noise, "uses_chunk", False) else None
            action, dec = jax.vmap(decoder.act)(dec)
            executed = action
            if noise is not None:
                executed, ns = jax.vmap(lambda s, a, r, v: noise.apply(s, a, noise_level, r, plan=v))(
                    ns, action, need, view)
            new = jax.vmap(env.step)(state, executed)
            live = state.done < 0.5  # finished episodes keep their final state
            state = _where(live, new, state)
            hist = jax.tree.map(lambda h, o: jnp.concatenate([h[:, 1:], o[:, None]], axis=1), hist,
                                observe(state.obs, t))
            solved = state.metrics["success"] > 0.5
            acc = {
                "success": jnp.maximum(acc["success"], solved.astype(jnp.float32)),
                "max_reward": jnp.maximum(acc["max_reward"], state.reward),
                "nan": jnp.maximum(acc["nan"], state.metrics.get("nan", zero)),
                "steps_to_success": jnp.where(solved & (acc["success"] < 0.5), t + 1, acc["steps_to_success"]),
                "metrics": jax.tree.map(jnp.maximum, acc["metrics"], state.metrics),
            }
            out = None
            if record:
                out = {"action": executed, "state": jax.vmap(env.state_vector)(state.data), "reward": state.reward}
                if isinstance(dec, dict) and "k" in dec:
                    out["chunk_size"] = dec["k"]
            return (state, hist, dec, ns, acc), out

        (state, _, _, _, acc), traj = jax.lax.scan(body, (state, hist, dec, ns, acc), jnp.arange(num_steps))
        result = {k: v for k, v in acc.items() if k != "metrics"}
        result.update({f"max_{k}": v for k, v in acc["metrics"].items()
                       if k not in ("success", "nan") and f"max_{k}" not in result and not k.startswith("max_")})
        # A NaN episode is a failure whatever its metrics said before.
        result["success"] = jnp.where(result["nan"] > 0, 0.0, result["success"])
        if record:
            result.update({k: jnp.swapaxes(v, 0, 1) for k, v in traj.items()})
        return result

    return run


def summarize(result: dict[str, Any]) -> dict:
    """Per-episode arrays -> success rate with its Wilson 95% interval, means of the max metrics."""
    import numpy as np

    from aloha_jax import stats

    r = jax.device_get(result)
    n = int(len(r["success"]))
    k = int(np.sum(r["success"] > 0.5))
    lo, hi = stats.wilson_interval(k, n)
    out = {"episodes": n, "successes": k, "success_rate": k / n, "success_ci95": [lo, hi],
           "nan_episodes": int(np.sum(r["nan"] > 0))}
    for key, v in r.items():
        if key.startswith("max_") and np.ndim(v) == 1:
            # Mean with a normal-approximation 95% interval (n is in the hundreds or thousands).
            m, half = float(np.mean(v)), float(1.96 * np.std(v, ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
            out[f"mean_{key}"] = m
            out[f"mean_{key}_ci95"] = [m - half, m + half]
    solved = r["success"] > 0.5
    out["mean_steps_to_success"] = float(np.mean(r["steps_to_success"][solved])) if k else None
    return out
