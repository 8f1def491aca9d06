"""Evaluation: roll a policy out in the batched env through a decoder and summarise with 95%
intervals. Episodes are sharded over all devices (episode axis; in a multi-process run every
process's, `aloha_jax.utils.distributed`, each process then holding every episode's results); the
compiled rollout is reused for every batch, noise level, seed and robustness setting."""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from aloha_jax import decoding, runs
from aloha_jax.data import demos
from aloha_jax.eval import report, rollout
from aloha_jax.utils import distributed, io
from aloha_jax.utils.progress import Progress
from aloha_jax.utils.seeds import episode_seeds
from envs.base import apply_overrides


def episode_keys(seed: int, episodes: int) -> jax.Array:
    """[episodes, 2] keys; episode i's key depends only on (seed, i). Episode i of seed S starts
    from the state of `generate_demos --seed S`'s episode i (the same per-episode seed)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    return jax.vmap(jax.random.PRNGKey)(jnp.asarray(episode_seeds(seed, episodes)))


def train_seed_overlap(train_seeds, seeds, episodes: int) -> int | None:
    """How many evaluation episodes (episode-seed sets `seeds`, `episodes` each) start from the
    initial state of a training demo (the same episode seed); None when the run does not record
    its demos' seeds (`train_episode_seeds` in its config.json)."""
    if train_seeds is None:
        return None
    train = {int(s) for s in train_seeds}
    return int(sum(len(train.intersection(episode_seeds(s, episodes).tolist())) for s in seeds))


def _same(a, b) -> bool:
    """Whether two decoders' static forms are equal (False where their fields do not compare)."""
    try:
        return type(a) is type(b) and bool(a == b)
    except Exception:  # e.g. a field holding arrays
        return False


def _pad(x: jax.Array, size: int) -> jax.Array:
    """[n, ...] -> [size, ...] by repeating the last row (one compiled shape for the last batch)."""
    return x if x.shape[0] == size else jnp.concatenate([x, jnp.repeat(x[-1:], size - x.shape[0], axis=0)])


class Evaluator:
    """One compiled rollout (env, policy, decoder, noise model, step count), reused for every
    batch, noise level and seed, and for every decoder with the same `static_form()` (open loop
    at any action horizon); episodes sharded over `devices` (default: `jax.devices()`, every process's)."""

    def __init__(self, env, policy, decoder, spec: rollout.RolloutSpec, *, devices=None, batch_size: int = 1000):
        """spec: the rollout's (`rollout.RolloutSpec`); its `every` > 0 reports progress to
        `episodes(progress=...)` from inside the rollout every this many steps (0: only after each
        batch; its `on_step` is this evaluator's own)."""
        self.mesh = Mesh(np.asarray(devices if devices is not None else jax.devices()), ("batch",))
        self.batch_size = batch_size - batch_size % self.mesh.size
        if self.batch_size < 1:
            raise ValueError(f"need at least {self.mesh.size} episodes per batch (one per device), got {batch_size}")
        self.steps = spec.num_steps
        self.action_size, self.chunk_size = env.action_size, policy.chunk_size
        self.decoder, self.record = decoder, spec.record
        self.check(decoder)
        self._tick = None  # the running batch's progress hook, read by the rollout's callback
        on_step = (lambda t: self._tick and self._tick(int(t))) if spec.every > 0 else None
        self.run = jax.jit(rollout.make_rollout(env, policy, decoder.static_form(),
                                                dataclasses.replace(spec, on_step=on_step)))
        self.sharding = NamedSharding(self.mesh, P("batch"))
        self.replicated = NamedSharding(self.mesh, P())

    def serves(self, decoder) -> bool:
        """Whether this evaluator's compiled rollout can run `decoder` (same static form)."""
        return _same(decoder.static_form(), self.decoder.static_form())

    def check(self, decoder):
        """Raises ValueError where `decoder` does not fit the policy (e.g. an action horizon past
        its chunk); abstract, so nothing is computed."""
        jax.eval_shape(lambda: decoder.init(self.action_size, self.chunk_size))

    def episodes(self, params, keys: jax.Array, noise_level: float = 0.0, weak_params=None,
                 progress=None, init=None, decoder=None, robust=None) -> tuple[dict, float]:
        """keys [E, 2], init (optional) [E, init_state_size] initial object states, decoder
        (optional: one this evaluator `serves`; default the one it was built for), robust
        (optional: {model name: {field: magnitude}} of the robustness models it was built with,
        `rollout.make_rollout`'s traced `robust`), progress (optional: called with the
        episode-steps done so far, of E * steps) ->
        (per-episode result arrays [E] (numpy), wall seconds)."""
        decoder = self.decoder if decoder is None else decoder
        if decoder is not self.decoder:  # the one it was built for was checked then
            if not self.serves(decoder):
                raise ValueError(f"this evaluator's rollout was compiled for {self.decoder}, not {decoder}")
            self.check(decoder)
        dec_args = {k: jnp.asarray(v) for k, v in decoder.traced().items()} or None
        robust = {m: {f: jnp.asarray(v, jnp.float32) for f, v in fs.items()} for m, fs in (robust or {}).items()}
        params = distributed.put(params, self.replicated)
        if weak_params is not None:
            weak_params = distributed.put(weak_params, self.replicated)
        level = jnp.asarray(noise_level, jnp.float32)
        e = keys.shape[0]
        b = min(self.batch_size, e + (-e) % self.mesh.size)
        parts, t0 = [], time.perf_counter()
        for start in range(0, e, b):
            k = keys[start:start + b]
            n = k.shape[0]
            if progress is not None:
                self._tick = lambda t, done=start * self.steps, n=n: progress(done + t * n)
            i = None if init is None else distributed.put(_pad(jnp.asarray(init[start:start + b], jnp.float32), b),
                                                          self.sharding)
            out = distributed.get(self.run(params, distributed.put(_pad(k, b), self.sharding), level, weak_params, i,
                                           dec_args, robust or None))
            parts.append({key: v[:n] for key, v in out.items()})
            self._tick = None
            if progress is not None:
                progress((start + n) * self.steps)
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}, time.perf_counter() - t0


def progress_interval(steps: int) -> int:
    """Steps between progress reports from inside a rollout of `steps` steps (about 20 a batch)."""
    return max(1, steps // 20)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Episodes:
    """Which episodes `run_episodes` runs and how: `episodes` of seed `seed` (`episode_keys`),
    `batch_size` a compiled call, `max_steps` steps each (0: the task's episode_length), under
    action noise `noise` (an `envs.noise` model, optional) at `noise_level`, sharded over
    `devices` (default: every device)."""

    episodes: int
    seed: int = 0
    batch_size: int = 1000
    max_steps: int = 0
    noise: Any = None
    noise_level: float = 0.0
    devices: Any = None

    def __post_init__(self):
        if self.max_steps < 0:
            raise ValueError(f"max_steps must be >= 0 (0: the task's episode_length), got {self.max_steps}")


def run_episodes(env, policy, params, decoder, spec: Episodes, *, progress=None, init=None) -> tuple[dict, float]:
    """init (optional): [episodes, init_state_size] initial object states; progress (optional):
    called with the episode-steps done, of episodes * steps, from inside the rollout too.
    -> (per-episode result arrays [episodes] (numpy), wall seconds)."""
    keys = episode_keys(spec.seed, spec.episodes)
    steps = spec.max_steps or int(env.config.episode_length)
    every = progress_interval(steps) if progress is not None else 0
    ev = Evaluator(env, policy, decoder, rollout.RolloutSpec(num_steps=steps, noise=spec.noise, every=every),
                   devices=spec.devices, batch_size=min(spec.batch_size, spec.episodes))
    return ev.episodes(params, keys, spec.noise_level, progress=progress, init=init)


def evaluate(env, policy, params, decoder, spec: Episodes, **kwargs) -> dict:
    """-> `report.summarize` of the episodes (`run_episodes`' `kwargs`), with their wall time and rate."""
    result, wall = run_episodes(env, policy, params, decoder, spec, **kwargs)
    summary = report.summarize(result, env.unwrapped.success_within, env.unwrapped.dt)
    summary["wall_s"] = round(wall, 2)
    summary["episodes_per_s"] = round(spec.episodes / wall, 2)
    return summary


def dataset_initial_states(path: str, env, episodes: int) -> np.ndarray:
    """The first `episodes` initial object states stored by generate_demos in `path`:
    [episodes, env.init_state_size]; a one-line error if they are missing or too few."""
    init = demos.load(path)["initial_state"]
    size = getattr(env, "init_state_size", None)
    if size is not None and init.shape[1:] != (size,):
        raise ValueError(f"{path}: initial_state has shape {init.shape[1:]} per episode, this env starts from ({size},)")
    if init.shape[0] < episodes:
        raise ValueError(f"{path} holds {init.shape[0]} episodes' initial states, asked for {episodes}")
    return init[:episodes]


def evaluate_run(policy_dir: str, workdir: str, overrides: dict | None = None, *, step: int | None = None,
                 init_from: str = "", progress: bool = False) -> dict:
    """Evaluates the run in `policy_dir` (reading nothing else) as its config's `eval` section
    says, with `overrides` of that section's entries (episodes, batch_size, seed, decoder,
    weights; a None value keeps the run's), at checkpoint `step` (None: the latest), and writes
    workdir/eval.json atomically (workdir/eval_init_from.json when `init_from` names a dataset
    whose episodes' initial states the rollouts start from, e.g. the training demos; progress:
    show a bar / progress lines; several processes: process 0 writes) -> the summary."""
    commit = io.git_commit()  # before the rollouts: the code that runs them, not HEAD at the end
    meta = runs.read_meta(policy_dir)
    cfg = eval_config(meta["config"].eval, overrides or {})
    config, env, policy, params, step = runs.load(policy_dir, cfg.weights, step)
    dec = decoding.make(cfg.decoder, policy)
    init = dataset_initial_states(init_from, env, cfg.episodes) if init_from else None
    steps = cfg.max_steps or int(env.config.episode_length)
    spec = Episodes(episodes=cfg.episodes, seed=cfg.seed, batch_size=cfg.batch_size, max_steps=cfg.max_steps)
    with Progress(cfg.episodes * steps, f"evaluate {cfg.decoder}", unit="ep-step", enabled=progress) as bar:
        summary = evaluate(env, policy, params, dec, spec, init=init, progress=bar.update_to if progress else None)
    summary.update(checkpoint_step=int(step), decoder=cfg.decoder, weights=cfg.weights, seed=cfg.seed)
    if init_from:
        summary["init_from"] = init_from
    else:  # episodes that start from a training demo's state (same episode seed), None if unknown
        summary["train_seed_overlap"] = train_seed_overlap(meta.get("train_episode_seeds"), [cfg.seed], cfg.episodes)
    if distributed.is_main():  # every process holds the summary; one writes it
        io.write_result(os.path.join(workdir, "eval_init_from.json" if init_from else "eval.json"),
                        {"config": config.to_dict(), "policy": policy_dir, "git_commit": commit, "card": io.card(),
                         "summary": summary})
    return summary


def eval_config(section, overrides: dict):
    """A run's `eval` config section with `overrides` ({entry: value}; None keeps the run's)
    applied; a ValueError names an entry the section lacks."""
    given = {k: v for k, v in overrides.items() if v is not None and v != ""}
    return apply_overrides(section, given, "the run's eval config")
