"""Evaluation: roll a policy out in the batched env through a decoder and summarise with 95%
intervals. Episodes are sharded over all local devices (episode axis); the compiled rollout is
reused for every batch."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from aloha_jax import rollout
from aloha_jax.data.demos import episode_seeds


def episode_keys(seed: int, episodes: int) -> jax.Array:
    """[episodes, 2] keys; episode i's key depends only on (seed, i)."""
    return jax.vmap(jax.random.PRNGKey)(jnp.asarray(episode_seeds(seed, episodes)))


def run_episodes(env, policy, params, decoder, episodes: int, batch_size: int, seed: int,
                 max_steps: int = 0, noise=None, noise_level: float = 0.0, devices=None,
                 progress=None) -> tuple[dict, float]:
    """-> (per-episode result arrays [episodes] (numpy), wall seconds)."""
    devices = devices if devices is not None else jax.devices()
    mesh = Mesh(np.asarray(devices), ("batch",))
    batch_size = min(batch_size, episodes)
    batch_size -= batch_size % mesh.size
    if batch_size < 1:
        raise ValueError(f"need at least {mesh.size} episodes per batch (one per device)")
    steps = max_steps or int(env.config.episode_length)
    run = jax.jit(rollout.make_rollout(env, policy, decoder, steps, noise))
    keys = episode_keys(seed, episodes)
    sharding = NamedSharding(mesh, P("batch"))
    params = jax.device_put(params, NamedSharding(mesh, P()))
    parts, t0 = [], time.perf_counter()
    for start in range(0, episodes, batch_size):
        k = keys[start:start + batch_size]
        n = k.shape[0]
        if n < batch_size:  # the last batch: pad with repeats (same compiled shape), drop after
            k = jnp.concatenate([k, jnp.repeat(k[-1:], batch_size - n, axis=0)])
        out = jax.device_get(run(params, jax.device_put(k, sharding), noise_level))
        parts.append({key: v[:n] for key, v in out.items()})
        if progress is not None:
            progress(start + n)
    result = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return result, time.perf_counter() - t0


def evaluate(env, policy, params, decoder, episodes: int, batch_size: int, seed: int,
             max_steps: int = 0, **kwargs) -> dict:
    result, wall = run_episodes(env, policy, params, decoder, episodes, batch_size, seed, max_steps, **kwargs)
    summary = rollout.summarize(result)
    summary["wall_s"] = round(wall, 2)
    summary["episodes_per_s"] = round(episodes / wall, 2)
    return summary


def evaluate_run(workdir, episodes=0, batch_size=0, seed=-1, decoder="", weights="", step=-1) -> dict:
    """Evaluates the run in `workdir` (defaults from its config's `eval` section) and writes
    DIR/eval.json atomically; -> the summary."""
    import os

    from aloha_jax import decoding, io, runs

    cfg = runs.read_config(workdir).eval
    config, env, policy, params, step = runs.load(workdir, weights or cfg.weights, None if step < 0 else step)
    dec_name = decoder or cfg.decoder
    dec = decoding.make(dec_name, policy)
    summary = evaluate(env, policy, params, dec, episodes or cfg.episodes, batch_size or cfg.batch_size,
                                cfg.seed if seed < 0 else seed, cfg.max_steps)
    summary.update(checkpoint_step=int(step), decoder=dec_name, weights=weights or cfg.weights)
    io.write_json(os.path.join(workdir, "eval.json"),
                  {"config": config.to_dict(), "git_commit": io.git_commit(), "summary": summary})
    return summary


def format_summary(env_name: str, s: dict) -> str:
    lo, hi = s["success_ci95"]
    extra = "".join(f", {k} {v:.3f} (95% CI {s[k + '_ci95'][0]:.3f}-{s[k + '_ci95'][1]:.3f})"
                    for k, v in s.items() if k.startswith("mean_max_") and not k.endswith("_ci95"))
    return (f"{env_name} [{s['decoder']}, step {s['checkpoint_step']}]: success {s['successes']}/{s['episodes']}"
            f" = {s['success_rate']:.3f} (95% CI {lo:.3f}-{hi:.3f}){extra}; NaN episodes {s['nan_episodes']};"
            f" {s['episodes_per_s']:.1f} episodes/s")
