"""Demonstrations: roll an expert out in the batched env, keep the successes, store them.

Dataset layout (one folder, documented in WORKSPACE.md):
    demos.npz   per-step arrays, episodes concatenated in order:
                  obs (or obs.<key> for dict observations) [N, ...], state [N, S] (the env's
                  `state_vector`: Push-T's 5 numbers, ALOHA's qpos; to re-render or replay), action [N, A], reward [N],
                  success [N] (after the step), strategy [N] (int, index into strategy_names),
                  phase [N] (int, index into phase_names; experts with phases, e.g. ALOHA),
                  episode_index [N], step_index [N];
                per-episode arrays: episode_ends [E] (exclusive end offsets), episode_seed [E]
                (uint32: `jax.random.PRNGKey(seed)` replays that episode), initial_state [E, ...],
                episode_strategy [E], episode_length [E]
    meta.json   env name and config, expert, strategy_names, counts, git commit, command flags
    summary.json  {"env", "episodes", "successes", "success_rate", "success_ci95"} over every
                  attempted episode, kept or not
"""

from __future__ import annotations

import os
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from aloha_jax.data import normalize
from aloha_jax.utils import io, stats
from aloha_jax.utils.seeds import episode_seeds

REQUIRED_KEYS = ("action", "reward", "success", "strategy", "episode_index", "step_index",
                 "episode_ends", "episode_seed", "initial_state", "episode_strategy", "episode_length")


def make_rollout(env, expert, max_steps: int) -> Callable:
    """A jitted function: seeds [B] uint32 -> dict of per-episode trajectories.

    Outputs (B episodes, T = max_steps): obs [B, T, ...] (before each action), state [B, T, 5],
    action [B, T, A], reward [B, T], success [B, T] (after the action), strategy [B],
    initial_state [B, ...], length [B] (steps until and including the first success, else T),
    succeeded [B].
    """
    base = env.unwrapped

    def one(seed):
        key = jax.random.PRNGKey(seed)
        k_env, k_exp = jax.random.split(key)
        state = env.reset(k_env)
        es = expert.init(k_exp)

        def body(carry, _):
            state, es, done = carry
            action, es = expert.act(es, state)
            new = env.step(state, action)
            # A finished episode stops changing; its later steps are cut off when stored.
            new = jax.tree.map(lambda old, nxt: jnp.where(done, old, nxt), state, new)
            out = {
                "obs": state.obs, "state": base.state_vector(state.data), "action": action,
                "reward": new.reward, "success": new.metrics["success"], "nan": new.metrics["nan"],
                "done": new.done > 0,
            }
            if hasattr(expert, "phase"):
                out["phase"] = expert.phase(es)
            return (new, es, done | (new.done > 0)), out

        (_, es, _), traj = jax.lax.scan(body, (state, es, jnp.zeros((), bool)), None, length=max_steps)
        # An episode lasts until the env says done (Push-T: on success; ALOHA runs its full
        # length) and succeeded if the task was solved at some step without a physics failure.
        done = traj.pop("done")
        length = jnp.where(jnp.any(done), jnp.argmax(done) + 1, max_steps)
        failed_nan = jnp.any(traj["nan"] > 0)
        succeeded = jnp.any(traj["success"] > 0) & ~failed_nan
        traj.update(strategy=expert.strategy(es), initial_state=state.info["init_state"],
                    length=length, succeeded=succeeded, failed_nan=failed_nan)
        return traj

    return jax.jit(jax.vmap(one))


def collect(env, expert, seed: int, num_episodes: int, batch_size: int, max_steps: int,
            progress: Callable | None = None):
    """Runs `num_episodes` expert episodes in batches. Returns (arrays to store, summary counts).

    Only successful episodes are kept, each cut where the env ended it (Push-T: its first
    success step; ALOHA: the full episode).
    """
    rollout = make_rollout(env, expert, max_steps)
    seeds = episode_seeds(seed, num_episodes)
    kept: dict[str, list] = {}
    n_success = n_nan = 0
    for start in range(0, num_episodes, batch_size):
        batch = seeds[start:start + batch_size]
        pad = batch_size - len(batch)  # keep one compiled shape for the last batch
        traj = jax.device_get(rollout(jnp.asarray(np.pad(batch, (0, pad)))))
        for b in range(len(batch)):
            n_nan += int(traj["failed_nan"][b])
            if not traj["succeeded"][b]:
                continue
            n_success += 1
            length = int(traj["length"][b])
            ep = _episode(traj, b, length, episode_index=len(kept.get("episode_seed", [])))
            ep["episode_seed"] = np.asarray([batch[b]], np.uint32)
            for key, value in ep.items():
                kept.setdefault(key, []).append(value)
        if progress is not None:
            progress(min(start + batch_size, num_episodes), n_success)
    arrays = {k: np.concatenate(v) for k, v in kept.items()}
    if arrays:
        arrays["episode_ends"] = np.cumsum(arrays["episode_length"]).astype(np.int64)
    return arrays, {"episodes": num_episodes, "successes": n_success, "nan_failures": n_nan}


def _episode(traj, b, length, episode_index):
    ep = {}
    obs = traj["obs"]
    if isinstance(obs, dict):
        for key, value in normalize.flatten_obs(obs).items():
            ep[f"obs.{key}"] = value[b, :length]
    else:
        ep["obs"] = obs[b, :length]
    for key in ("state", "action", "reward", "success", "phase"):
        if key in traj:
            ep[key] = traj[key][b, :length]
    ep["strategy"] = np.full(length, traj["strategy"][b], np.int32)
    ep["episode_index"] = np.full(length, episode_index, np.int32)
    ep["step_index"] = np.arange(length, dtype=np.int32)
    ep["initial_state"] = traj["initial_state"][b][None]
    ep["episode_strategy"] = np.asarray([traj["strategy"][b]], np.int32)
    ep["episode_length"] = np.asarray([length], np.int32)
    return ep


def summary(env_name: str, counts: dict) -> dict:
    lo, hi = stats.wilson_interval(counts["successes"], counts["episodes"])
    return {
        "env": env_name,
        "episodes": counts["episodes"],
        "successes": counts["successes"],
        "success_rate": counts["successes"] / counts["episodes"],
        "success_ci95": [lo, hi],
    }


def write(workdir: str, arrays: dict, meta: dict, summary_: dict) -> None:
    """Writes demos.npz, meta.json, then summary.json (last, so its presence marks a full run).
    meta's `git_commit` (read when the run began) is kept; without one, the checkout's now."""
    os.makedirs(workdir, exist_ok=True)
    path = os.path.join(workdir, "demos.npz")
    if arrays:
        io.write_npz(path, arrays)
    elif os.path.exists(path):  # no success this time: leave no stale dataset beside the summary
        os.remove(path)
    io.write_result(os.path.join(workdir, "meta.json"), {"git_commit": io.git_commit(), **meta, "card": io.card()})
    io.write_result(os.path.join(workdir, "summary.json"), summary_)


def first_episodes(arrays: dict, n: int) -> dict:
    """`load`'s arrays cut to their first `n` episodes (all where n is 0 or at least their
    number): per-step arrays to those episodes' steps, per-episode ones to n rows."""
    ends = arrays["episode_ends"]
    if not n or n >= len(ends):
        return arrays
    steps, total = int(ends[n - 1]), int(ends[-1])
    cut = lambda k, v: v if k == "episode_ends" else (v[:steps] if len(v) == total else v[:n] if len(v) == len(ends) else v)
    return {**{k: cut(k, v) for k, v in arrays.items()}, "episode_ends": ends[:n]}


def load_meta(workdir: str) -> dict:
    """DIR/meta.json of a generate_demos run ({} when absent); a corrupt file raises ValueError."""
    path = os.path.join(workdir, "meta.json")
    return io.read_json(path) if os.path.exists(path) else {}


def digest(workdir: str) -> str | None:
    """`io.file_digest` of DIR/demos.npz (None when absent): names the exact set, as a set rebuilt on
    another CPU or with another batch size can differ in the last float."""
    path = os.path.join(workdir, "demos.npz")
    return io.file_digest(path) if os.path.exists(path) else None


def load(workdir: str) -> dict[str, np.ndarray]:
    """Reads demos.npz (no pickle) and checks it; raises ValueError naming what is wrong."""
    path = os.path.join(workdir, "demos.npz")
    if not os.path.exists(path):
        raise ValueError(f"no dataset at {path} (expected demos.npz written by experiments.generate_demos)")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as e:  # zipfile / format errors: a corrupt or foreign file
        raise ValueError(f"cannot read dataset {path}: {type(e).__name__}: {e}") from None
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if not any(k == "obs" or k.startswith("obs.") for k in arrays):
        missing.append("obs")
    if missing:
        raise ValueError(f"dataset {path} lacks keys {missing}; it has {sorted(arrays)}")
    n = len(arrays["action"])
    per_step = [k for k in arrays if k in ("obs", "state", "reward", "success", "strategy",
                                           "episode_index", "step_index") or k.startswith("obs.")]
    bad = {k: arrays[k].shape for k in per_step if len(arrays[k]) != n}
    if bad:
        raise ValueError(f"dataset {path}: per-step arrays must have {n} rows like 'action'; got {bad}")
    ends = arrays["episode_ends"]
    if len(ends) == 0 or ends[-1] != n or np.any(np.diff(ends) <= 0):
        raise ValueError(f"dataset {path}: episode_ends must increase and end at {n}, got {ends[-3:]}")
    return arrays
