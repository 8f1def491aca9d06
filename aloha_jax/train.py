"""The training loop: one jitted update (optax AdamW, warmup + cosine, gradient clipping, an EMA of
the parameters), data parallel over all local devices, orbax checkpoints, resumable step for step.

Everything random is a function of (config.seed, step): batch k is `sampler(dataset, k)` and the
update's key is `fold_in(key, k)`, so a run killed after step k and resumed from its checkpoint
produces the same parameters as one that never stopped.

Workdir layout (WORKSPACE.md): config.json, norm_stats.npz, checkpoints/<step>/ (orbax: train
state + JSON metadata), metrics.jsonl, tensorboard/ (tensorboardX event files).
"""

from __future__ import annotations

import json
import os
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax
import orbax.checkpoint as ocp
from flax import struct
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from orbax.checkpoint.checkpoint_managers import preservation_policy

from aloha_jax import io
from aloha_jax.data import dataset as dataset_lib
from aloha_jax.data.normalize import Normalizer


def default_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.seed = 0
    c.batch_size = 64
    c.num_steps = 1000
    c.lr = 1e-4
    c.weight_decay = 1e-6
    c.warmup_steps = 500
    c.final_lr_fraction = 0.0  # cosine decays to lr * this
    c.grad_clip = 1.0
    c.ema_decay = 0.9999  # max decay of Diffusion Policy's EMA warmup schedule; 0 disables EMA
    c.ema_power = 0.75
    c.steps_per_call = 10  # updates fused into one jit call (lax.scan): less dispatch overhead
    c.log_every = 100
    c.ckpt_every = 1000
    c.keep = 3  # most recent checkpoints kept, besides the best by `best_metric`
    c.keep_steps = ()  # and these steps for good, e.g. an early checkpoint as BID's weak policy
    c.best_metric = "loss"  # minimised; a metric the policy's loss returns
    c.async_checkpoints = True
    c.max_seconds = 0.0  # > 0: stop (with a checkpoint) after this much training wall time, e.g. a
    # lease; counted from the end of the first call, which compiles (its time: `first_call_s`)
    c.stop_step = 0  # > 0: stop (with a checkpoint) at this step, the lr schedule still spanning
    # num_steps: replays exactly a run that max_seconds cut there (its checkpoint's step)
    return c


@struct.dataclass
class TrainState:
    step: jax.Array
    params: Any
    ema_params: Any
    opt_state: Any


def make_optimizer(config: ml_collections.ConfigDict) -> tuple[optax.GradientTransformation, Callable]:
    schedule = optax.warmup_cosine_decay_schedule(
        init_value=0.0, peak_value=config.lr, warmup_steps=max(int(config.warmup_steps), 1),
        decay_steps=max(int(config.num_steps), int(config.warmup_steps) + 1),
        end_value=config.lr * config.final_lr_fraction)
    tx = optax.chain(optax.clip_by_global_norm(config.grad_clip),
                     optax.adamw(schedule, weight_decay=config.weight_decay))
    return tx, schedule


def ema_decay(config, step):
    """Diffusion Policy's EMAModel warmup: 1 - (1 + step) ** -power, capped at ema_decay."""
    d = 1.0 - (1.0 + step.astype(jnp.float32)) ** -config.ema_power
    return jnp.clip(d, 0.0, config.ema_decay)


def check_config(config: ml_collections.ConfigDict) -> None:
    defaults = default_config()
    unknown = sorted(set(config.keys()) - set(defaults.keys()))
    if unknown:
        raise ValueError(f"unknown train config key(s) {unknown}; valid: {sorted(defaults.keys())}")
    for key in ("log_every", "ckpt_every"):
        if config[key] % config.steps_per_call:
            raise ValueError(f"train.{key} ({config[key]}) must be a multiple of steps_per_call ({config.steps_per_call})")
    if config.num_steps % config.steps_per_call:
        raise ValueError(f"train.num_steps ({config.num_steps}) must be a multiple of steps_per_call ({config.steps_per_call})")
    if config.stop_step and (config.stop_step % config.steps_per_call or not 0 < config.stop_step <= config.num_steps):
        raise ValueError(f"train.stop_step ({config.stop_step}) must be 0 or a multiple of steps_per_call "
                         f"({config.steps_per_call}) in (0, num_steps = {config.num_steps}]")


class Trainer:
    """Builds the sharded update for one policy and dataset; `run` trains with checkpoints."""

    def __init__(self, config: ml_collections.ConfigDict, policy, dataset: dataset_lib.Dataset,
                 devices=None):
        check_config(config)
        self.config, self.policy, self.dataset = config, policy, dataset
        self.mesh = Mesh(np.asarray(devices if devices is not None else jax.devices()), ("batch",))
        n = self.mesh.size
        if config.batch_size % n:
            raise ValueError(f"batch_size {config.batch_size} must be divisible by the {n} devices")
        self.replicated = NamedSharding(self.mesh, P())
        self.batch_sharding = NamedSharding(self.mesh, P("batch"))
        self.tx, self.schedule = make_optimizer(config)
        # Separate streams for the data order, the initial parameters and the per-step keys.
        self.sampler = dataset_lib.make_sampler(dataset, config.batch_size, config.seed * 2 + 1)
        self.init_key, self.key = jax.random.split(jax.random.PRNGKey(config.seed))
        self.data = jax.device_put(dataset, self.replicated)
        self._update = jax.jit(self._updates, donate_argnums=0)

    def init_state(self) -> TrainState:
        example = self.sampler(self.dataset, 0)
        # Jitted: run eagerly, a network's initialisers compile one small program per op and
        # shape (some 200, ~10 s on the CPU); jitted they are one.
        params = jax.jit(self.policy.init)(self.init_key, example)
        # A separate EMA copy: donating the state must not donate one buffer twice.
        state = TrainState(step=jnp.zeros((), jnp.int32), params=params, ema_params=jax.tree.map(jnp.copy, params),
                           opt_state=jax.jit(self.tx.init)(params))
        return jax.device_put(state, self.replicated)

    def _one(self, state: TrainState, data) -> tuple[TrainState, dict]:
        batch = self.sampler(data, state.step)
        batch = jax.lax.with_sharding_constraint(batch, self.batch_sharding)
        rng = jax.random.fold_in(self.key, state.step)
        (_, metrics), grads = jax.value_and_grad(self.policy.loss, has_aux=True)(state.params, batch, rng)
        updates, opt_state = self.tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        if self.config.ema_decay > 0:
            d = ema_decay(self.config, state.step)
            ema = jax.tree.map(lambda e, p: d * e + (1 - d) * p, state.ema_params, params)
        else:
            ema = params
        metrics = dict(metrics, grad_norm=optax.tree.norm(grads), lr=self.schedule(state.step))
        return TrainState(state.step + 1, params, ema, opt_state), metrics

    def _updates(self, state: TrainState, data) -> tuple[TrainState, dict]:
        """`steps_per_call` updates in one lax.scan; metrics averaged over them."""
        state, metrics = jax.lax.scan(lambda s, _: self._one(s, data), state, None,
                                      length=self.config.steps_per_call)
        return state, jax.tree.map(jnp.mean, metrics)

    def update(self, state: TrainState) -> tuple[TrainState, dict]:
        return self._update(state, self.data)

    # ---- checkpoints ----

    def manager(self, workdir: str, read_only: bool = False) -> ocp.CheckpointManager:
        c = self.config
        policy = preservation_policy.AnyPreservationPolicy([
            preservation_policy.LatestN(c.keep),
            preservation_policy.BestN(get_metric_fn=lambda m: m[c.best_metric], reverse=True, n=1),
            preservation_policy.CustomSteps(tuple(int(s) for s in c.keep_steps)),
        ])
        options = ocp.CheckpointManagerOptions(
            preservation_policy=policy, best_fn=lambda m: m[c.best_metric], best_mode="min",
            enable_async_checkpointing=bool(c.async_checkpoints), read_only=read_only, create=not read_only)
        return open_manager(os.path.join(os.path.abspath(workdir), "checkpoints"), options)

    def run(self, workdir: str, meta: dict, progress: bool = True, stop_after: int | None = None) -> TrainState:
        """Trains to config.num_steps, resuming from the latest checkpoint in workdir if any.

        meta: JSON-serialisable run description (configs, dataset, git commit) stored with every
        checkpoint. stop_after: return early after this many steps (tests of resume).
        """
        c = self.config
        os.makedirs(workdir, exist_ok=True)
        mgr = self.manager(workdir)
        state = self.init_state()
        if mgr.latest_step() is not None:
            state = restore(mgr, state, mgr.latest_step())
        start = int(state.step)
        writer = _metrics_writer(workdir)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=c.num_steps, initial=start, unit="step", desc="train")
        t0, last = time.perf_counter(), start
        t_start, compile_s = None, None
        try:
            while int(state.step) < (c.stop_step or c.num_steps):
                state, metrics = self.update(state)
                step = int(state.step)
                if t_start is None:
                    # The first call compiles the update (a minute for ACT on a GPU host): keep it
                    # out of the rates and of max_seconds, which budget training, and log it once.
                    jax.block_until_ready(metrics)
                    compile_s = time.perf_counter() - t0
                    t0 = t_start = time.perf_counter()
                    last = step
                if step % c.log_every == 0 or step == c.num_steps:
                    metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                    if compile_s is not None:
                        metrics["first_call_s"], compile_s = compile_s, None
                    dt = max(time.perf_counter() - t0, 1e-9)
                    metrics["steps_per_s"] = (step - last) / dt
                    metrics["samples_per_s"] = metrics["steps_per_s"] * c.batch_size
                    t0, last = time.perf_counter(), step
                    writer(step, metrics)
                    if bar is not None:
                        bar.update(step - bar.n)
                        bar.set_postfix(loss=f"{metrics['loss']:.4f}", steps_s=f"{metrics['steps_per_s']:.1f}")
                    last_metric = metrics[c.best_metric]
                stopping = (stop_after is not None and step - start >= stop_after) or (
                    c.max_seconds > 0 and time.perf_counter() - t_start > c.max_seconds) or (
                    0 < c.stop_step <= step)
                if step % c.ckpt_every == 0 or step == c.num_steps or stopping:
                    if step % c.log_every and step != c.num_steps:  # metric of this very call
                        last_metric = float(metrics[c.best_metric])
                    mgr.save(step, args=ocp.args.Composite(
                        state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)),
                        metrics={c.best_metric: last_metric})
                if stopping:
                    break
        finally:
            mgr.wait_until_finished()
            mgr.close()
            writer.close()
            if bar is not None:
                bar.close()
        return state


class _Writer:
    """metrics.jsonl (appended, one JSON object per log step) + tensorboardX scalars."""

    def __init__(self, workdir):
        self.path = os.path.join(workdir, "metrics.jsonl")
        try:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(os.path.join(workdir, "tensorboard"))
        except ImportError:  # tensorboardX is a dependency; tolerate its absence on bare boxes
            self.tb = None

    def __call__(self, step, metrics):
        with open(self.path, "a") as f:
            f.write(json.dumps({"step": step, **metrics}) + "\n")
        if self.tb is not None:
            for k, v in metrics.items():
                self.tb.add_scalar(f"train/{k}", v, step)

    def close(self):
        if self.tb is not None:
            self.tb.close()


def _metrics_writer(workdir):
    return _Writer(workdir)


def open_manager(directory: str, options: ocp.CheckpointManagerOptions) -> ocp.CheckpointManager:
    """An orbax CheckpointManager; unreadable checkpoint metadata raises a one-line ValueError."""
    try:
        mgr = ocp.CheckpointManager(directory, options=options)
        mgr.all_steps()
        return mgr
    except Exception as e:
        raise ValueError(f"cannot open checkpoints in {directory}: {type(e).__name__}: "
                         f"{str(e).splitlines()[0][:200] if str(e) else ''}") from None


def restore(mgr: ocp.CheckpointManager, target: TrainState, step: int) -> TrainState:
    """Restores `step` into the structure (and shardings) of `target`; a missing or corrupt
    checkpoint raises ValueError naming it."""
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
    try:
        out = mgr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract)))
    except Exception as e:
        raise ValueError(f"cannot restore checkpoint step {step} in {mgr.directory}: "
                         f"{type(e).__name__}: {str(e).splitlines()[0][:200]}") from None
    return out["state"]


def write_run_files(workdir: str, config: ml_collections.ConfigDict, normalizer: Normalizer) -> dict:
    """config.json and norm_stats.npz (atomically): what evaluation needs besides the weights."""
    meta = {"config": json.loads(config.to_json()), "git_commit": io.git_commit()}
    io.write_json(os.path.join(workdir, "config.json"), meta)
    io.write_npz(os.path.join(workdir, "norm_stats.npz"), normalizer.to_arrays())
    return meta
