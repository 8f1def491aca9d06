"""The training loop: one jitted update (optax AdamW, warmup + cosine, gradient clipping, or the
policy's own optimiser; an EMA of the parameters, optionally DrQ's random shift of the camera images), data parallel over all
devices (in a multi-process run every process's, `aloha_jax.utils.distributed`: each process runs
the same loop on the same data, the batch sharded over the global mesh), orbax checkpoints (every
process saves; process 0 writes the logs), resumable step for step.

Everything random is a function of (config.seed, step): batch k is `sampler(dataset, k)` and the
update's key is `fold_in(key, k)`, so a run killed after step k and resumed from its checkpoint
produces the same parameters as one that never stopped.

Workdir layout (WORKSPACE.md): config.json, norm_stats.npz (`aloha_jax.runs`), checkpoints/<step>/
(orbax: train state + JSON metadata), metrics.jsonl, tensorboard/ (`aloha_jax.train.metrics`).
"""

from __future__ import annotations

import json
import os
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

from aloha_jax import policies, runs
from aloha_jax.data import augment
from aloha_jax.data import dataset as dataset_lib
from aloha_jax.train import metrics as metrics_lib
from aloha_jax.utils import distributed


def default_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.seed = 0
    c.batch_size = 64
    c.num_steps = 1000
    c.lr = 1e-4
    c.weight_decay = 1e-6
    c.b1, c.b2 = 0.9, 0.999  # AdamW's betas (torch's defaults, ACT's; Diffusion Policy: 0.95, 0.999)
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
    c.max_seconds = 0.0  # > 0: stop (with a checkpoint) after this much training wall time,
    # counted from the end of the first call, which compiles (its time: `first_call_s`)
    # > 0: DrQ's random shift of the camera images by up to this many pixels (DrQ: 4 at 84 x 84;
    # ACT and LeRobot train without augmentation, so 0)
    c.random_shift = 0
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
                     optax.adamw(schedule, b1=config.b1, b2=config.b2, weight_decay=config.weight_decay))
    return tx, schedule


def ema_decay(config, step):
    """Diffusion Policy's EMAModel warmup at the update after optimiser step `step` (0-based):
    1 - (1 + s) ** -power with s = max(step - 1, 0) (its update_after_step 0, inv_gamma 1), capped
    at ema_decay; the first two updates copy the parameters."""
    s = jnp.maximum(step.astype(jnp.float32) - 1.0, 0.0)
    return jnp.clip(1.0 - (1.0 + s) ** -config.ema_power, 0.0, config.ema_decay)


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
    if config.random_shift < 0 or config.random_shift != int(config.random_shift):
        raise ValueError(f"train.random_shift ({config.random_shift}) must be a whole number of pixels >= 0")
    if config.stop_step and (config.stop_step % config.steps_per_call or not 0 < config.stop_step <= config.num_steps):
        raise ValueError(f"train.stop_step ({config.stop_step}) must be 0 or a multiple of steps_per_call "
                         f"({config.steps_per_call}) in (0, num_steps = {config.num_steps}]")


class Trainer:
    """Builds the sharded update for one policy and dataset; `run` trains with checkpoints."""

    def __init__(self, config: ml_collections.ConfigDict, policy, dataset: dataset_lib.Dataset,
                 devices=None):
        check_config(config)
        if config.random_shift and not augment.has_images(dataset.obs):
            raise ValueError(f"train.random_shift ({config.random_shift}) shifts camera images, and the dataset has none; "
                             "set it to 0")
        self.config, self.policy, self.dataset = config, policy, dataset
        self.mesh = Mesh(np.asarray(devices if devices is not None else jax.devices()), ("batch",))
        n = self.mesh.size
        if config.batch_size % n:
            raise ValueError(f"batch_size {config.batch_size} must be divisible by the {n} devices")
        self.replicated = NamedSharding(self.mesh, P())
        self.batch_sharding = NamedSharding(self.mesh, P("batch"))
        self.tx, self.schedule = policy.optimizer(config) or make_optimizer(config)
        # Separate streams for the data order, the initial parameters and the per-step keys.
        self.sampler = dataset_lib.make_sampler(dataset, config.batch_size, config.seed * 2 + 1)
        self.init_key, self.key = jax.random.split(jax.random.PRNGKey(config.seed))
        self.shift_key = jax.random.fold_in(jax.random.PRNGKey(config.seed), 2)  # augmentation's own stream
        self.data = distributed.put(dataset, self.replicated)
        self._update = jax.jit(self._updates, donate_argnums=0)
        # Jitted: run eagerly, a network's initialisers compile one small program per op and
        # shape (some 200, ~10 s on the CPU); jitted they are one, compiled once per trainer.
        self._init_params, self._init_opt = jax.jit(policy.init), jax.jit(self.tx.init)

    def init_state(self) -> TrainState:
        params = self._init_params(self.init_key, self.sampler(self.dataset, 0))
        # A separate EMA copy: donating the state must not donate one buffer twice.
        state = TrainState(step=jnp.zeros((), jnp.int32), params=params, ema_params=jax.tree.map(jnp.copy, params),
                           opt_state=self._init_opt(params))
        return distributed.put(state, self.replicated)

    def _one(self, state: TrainState, data, perms) -> tuple[TrainState, dict]:
        batch = self.sampler(data, state.step, perms)
        batch = jax.lax.with_sharding_constraint(batch, self.batch_sharding)
        rng = jax.random.fold_in(self.key, state.step)
        if self.config.random_shift:
            batch = dict(batch, obs=augment.random_shift(batch["obs"], jax.random.fold_in(self.shift_key, state.step),
                                                           int(self.config.random_shift)))
        (_, metrics), grads = jax.value_and_grad(self.policy.loss, has_aux=True)(state.params, batch, rng,
                                                                                step=state.step)
        updates, opt_state = self.tx.update(grads, state.opt_state, state.params)
        params = self.policy.after_update(state.params, optax.apply_updates(state.params, updates), batch, state.step)
        if self.config.ema_decay > 0:
            d = ema_decay(self.config, state.step)
            ema = jax.tree.map(lambda e, p: d * e + (1 - d) * p, state.ema_params, params)
        else:
            ema = params
        metrics = dict(metrics, grad_norm=optax.tree.norm(grads), lr=self.schedule(state.step))
        return TrainState(state.step + 1, params, ema, opt_state), metrics

    def _updates(self, state: TrainState, data) -> tuple[TrainState, dict]:
        """`steps_per_call` updates in one lax.scan; metrics averaged over them."""
        perms = self.sampler.epoch_perms(state.step, self.config.steps_per_call)
        state, metrics = jax.lax.scan(lambda s, _: self._one(s, data, perms), state, None,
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
        return runs.open_manager(os.path.join(os.path.abspath(workdir), runs.CHECKPOINTS), options)

    def run(self, workdir: str, meta: dict, progress: bool = True, stop_after: int | None = None) -> TrainState:
        """Trains to config.num_steps (or stop_step), resuming from the latest checkpoint in workdir.

        meta: JSON-serialisable run description (configs, dataset, git commit) stored with every
        checkpoint. stop_after: return early after this many steps (tests of resume).
        """
        c = self.config
        os.makedirs(workdir, exist_ok=True)
        mgr = self.manager(workdir)
        state = self.init_state()
        if mgr.latest_step() is not None:
            state = runs.restore(mgr, mgr.latest_step(), state)
        start = int(state.step)
        writes = distributed.is_main()  # every process trains and saves its part; one logs
        log = metrics_lib.Logger(workdir, c.batch_size, c.num_steps, start, progress and writes, write=writes)
        try:
            while int(state.step) < (c.stop_step or c.num_steps):
                state, metrics = self.update(state)
                step = int(state.step)
                if log.first_call_s is None:
                    log.first_call(step, metrics)
                if step % c.log_every == 0 or step == c.num_steps:
                    log(step, metrics)
                stopping = self._stopping(step, start, stop_after, log.training_s())
                if step % c.ckpt_every == 0 or step == c.num_steps or stopping:
                    mgr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)),
                             metrics={c.best_metric: float(metrics[c.best_metric])})
                if stopping:
                    break
        finally:
            mgr.wait_until_finished()
            mgr.close()
            log.close()
        return state

    def _stopping(self, step: int, start: int, stop_after: int | None, training_s: float) -> bool:
        """Whether to stop (with a checkpoint) after this step: stop_after steps done this run,
        max_seconds of training spent (process 0's clock, so that every process stops at the same
        step), or stop_step reached."""
        c = self.config
        return ((stop_after is not None and step - start >= stop_after) or 0 < c.stop_step <= step
                or (c.max_seconds > 0 and distributed.from_main(training_s > c.max_seconds)))


def label_config(config: ml_collections.ConfigDict):
    """The chunk-label heuristic's config for a policy with a chunk-size head (else None): the
    experiment's `chunk_labels` (default: `chunk_labels.default_config(env)`), whose sizes must be
    the policy's `chunk_sizes`."""
    from aloha_jax.data import chunk_labels

    sizes = tuple(config.policy.get("chunk_sizes", ()) or ())
    if not sizes:
        return None
    labels = config.get("chunk_labels") or chunk_labels.default_config(config.env)
    if tuple(labels.sizes) != sizes:
        raise ValueError(f"chunk_labels.sizes {tuple(labels.sizes)} differ from policy.chunk_sizes {sizes}")
    return labels


def build(config: ml_collections.ConfigDict, workdir: str | None = None):
    """An experiment config -> (env, dataset, normalizer, policy, episode seeds of the training
    demos [E]). Reads config.dataset and writes nothing; a resumed run (workdir holding its
    norm_stats.npz) keeps the statistics it started with."""
    if workdir:
        check_resumable(workdir, config)
    env = runs.make_env(config)
    p = config.policy
    data, norm, seeds = dataset_lib.load(config.dataset, p.obs_horizon, p.horizon, p.get("norm_mode", "minmax"),
                                         config.max_episodes, label_config(config))
    dataset_lib.check_compatible(data, env)
    stored = os.path.join(workdir, runs.STATS) if workdir else None
    if stored and os.path.exists(stored):
        norm = runs.read_normalizer(stored)
    return env, data, norm, policies.make(p, norm, env.action_size), seeds


def check_resumable(workdir: str, config: ml_collections.ConfigDict) -> None:
    """A folder that already holds a run's checkpoints resumes only with the env and policy they
    were trained with; anything else raises a one-line ValueError before a file is written."""
    if not os.path.isdir(os.path.join(workdir, runs.CHECKPOINTS)) or not os.path.exists(os.path.join(workdir, runs.CONFIG)):
        return
    stored, given = runs.read_config(workdir).to_dict(), json.loads(config.to_json())  # both as JSON has them
    def flat(c):  # the policy over its defaults, as policies.make builds it
        defaults = json.loads(policies.default_config(c["policy"]["name"]).to_json())
        return {"env": c.get("env"), "obs_type": c.get("obs_type"), "env_config": c.get("env_config", ""),
                **{f"policy.{k}": v for k, v in {**defaults, **c["policy"]}.items()}}

    old, new = flat(stored), flat(given)
    differ = [f"{k}: {old.get(k)} there, {new.get(k)} now" for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    if differ:
        raise ValueError(f"{workdir} holds checkpoints of another run ({'; '.join(differ)}); resume with its own "
                         "config or choose a new --workdir")
