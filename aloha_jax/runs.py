"""A training run on disk: build its parts from an experiment config, or load a finished one.

Workdir files (written by `experiments.train`): config.json ({"config", "git_commit"}),
norm_stats.npz, checkpoints/<step>/ (orbax). See WORKSPACE.md.
"""

from __future__ import annotations

import json
import os

import jax
import ml_collections
import numpy as np

from aloha_jax import policies
from aloha_jax.data import dataset as dataset_lib
from aloha_jax.data.normalize import Normalizer

WEIGHTS = ("ema", "params")


def make_env(config: ml_collections.ConfigDict):
    import envs

    return envs.load(config.env, obs_type=config.obs_type)


def build(config: ml_collections.ConfigDict, workdir: str | None = None):
    """-> (env, dataset, normalizer, policy). A resumed run (workdir holding norm_stats.npz) keeps
    the statistics it started with."""
    env = make_env(config)
    p = config.policy
    data, norm = dataset_lib.load(config.dataset, p.obs_horizon, p.horizon, p.get("norm_mode", "minmax"),
                                  config.max_episodes, chunk_label_config(config))
    dataset_lib.check_compatible(data, env)
    stored = os.path.join(workdir, "norm_stats.npz") if workdir else None
    if stored and os.path.exists(stored):
        norm = read_normalizer(stored)
    return env, data, norm, policies.make(p, norm, env.action_size)


def chunk_label_config(config: ml_collections.ConfigDict):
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


def read_normalizer(path: str) -> Normalizer:
    try:
        with np.load(path, allow_pickle=False) as f:
            return Normalizer.from_arrays({k: f[k] for k in f.files})
    except Exception as e:
        raise ValueError(f"cannot read normalisation statistics {path}: {type(e).__name__}: {e}") from None


def read_config(workdir: str) -> ml_collections.ConfigDict:
    path = os.path.join(workdir, "config.json")
    if not os.path.exists(path):
        raise ValueError(f"no trained run at {workdir}: {path} is missing (written by experiments.train)")
    try:
        with open(path) as f:
            return ml_collections.ConfigDict(json.load(f)["config"])
    except (ValueError, KeyError) as e:
        raise ValueError(f"cannot read run config {path}: {type(e).__name__}: {e}") from None


def load(workdir: str, weights: str = "ema", step: int | None = None):
    """-> (config, env, policy, params, step) of the run in `workdir` (its latest checkpoint by
    default). Missing or corrupt files raise ValueError naming them."""
    import orbax.checkpoint as ocp

    if weights not in WEIGHTS:
        raise ValueError(f"unknown weights {weights!r}; valid: {list(WEIGHTS)}")
    config = read_config(workdir)
    norm = read_normalizer(os.path.join(workdir, "norm_stats.npz"))
    env = make_env(config)
    policy = policies.make(config.policy, norm, env.action_size)
    ckpt_dir = os.path.join(os.path.abspath(workdir), "checkpoints")
    if not os.path.isdir(ckpt_dir):
        raise ValueError(f"no checkpoints in {workdir} ({ckpt_dir} is missing)")
    from aloha_jax.train import open_manager

    mgr = open_manager(ckpt_dir, ocp.CheckpointManagerOptions(read_only=True, create=False))
    try:
        steps = mgr.all_steps()
        if not steps:
            raise ValueError(f"no checkpoints in {ckpt_dir}")
        step = max(steps) if step is None else step
        if step not in steps:
            raise ValueError(f"no checkpoint at step {step} in {ckpt_dir}; have {sorted(steps)}")
        try:
            out = mgr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore()))
        except Exception as e:
            raise ValueError(f"cannot restore checkpoint step {step} in {ckpt_dir}: "
                             f"{type(e).__name__}: {str(e).splitlines()[0][:200]}") from None
    finally:
        mgr.close()
    state = out["state"]
    key = "ema_params" if weights == "ema" else "params"
    if not isinstance(state, dict) or key not in state:
        raise ValueError(f"checkpoint step {step} in {ckpt_dir} holds no {key!r}")
    return config, env, policy, jax.tree.map(jax.numpy.asarray, state[key]), step
