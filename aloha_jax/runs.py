"""A run folder: what training writes and evaluation reads, and nothing else is needed to
evaluate a run (never its training data).

    config.json     {"config": the experiment config, "git_commit", "card", "train_episode_seeds": [E]
                     (the demos' episode seeds, to tell evaluation episodes that start from a
                     training demo's initial state), "command", ...}
    norm_stats.npz  the normaliser's statistics (`Normalizer.to_arrays`)
    checkpoints/<step>/   orbax: `state` (a TrainState or, exported, {"ema_params"|"params": ...})

    config, env, policy, params, step = runs.load("RUN")          # latest checkpoint, eval weights
"""

from __future__ import annotations

import json
import os

import jax
import ml_collections
import numpy as np
import orbax.checkpoint as ocp

from aloha_jax import policies
from aloha_jax.data.normalize import Normalizer
from aloha_jax.utils import io, overrides

WEIGHTS = ("ema", "params")


def weights_key(weights: str) -> str:
    """The TrainState field that holds `weights` ("ema" or "params")."""
    return "ema_params" if weights == "ema" else "params"
CONFIG, STATS, CHECKPOINTS = "config.json", "norm_stats.npz", "checkpoints"


def make_env(config: ml_collections.ConfigDict):
    """The run's env: `config.env` with its `obs_type` and `env_config` ('key=value;key=value',
    e.g. "cameras=('top','left_wrist');image_size=(96,128)"; run folders without the key use
    the task's defaults)."""
    import envs

    text = config.get("env_config", "")
    given = overrides.parse(envs.get_default_config(config.env), text, config.env)
    if "obs_type" in given:
        raise ValueError(f"env_config {text!r}: the observation is the config's obs_type, not an env_config key")
    return envs.load(config.env, obs_type=config.obs_type, **given)


def describe(config: ml_collections.ConfigDict, **meta) -> dict:
    """What config.json holds: {"config", "git_commit", "card" (the device it trained on), **meta}."""
    return {"config": json.loads(config.to_json()), "git_commit": io.git_commit(), "card": io.card(), **meta}


def write(workdir: str, config: ml_collections.ConfigDict, normalizer: Normalizer, **meta) -> dict:
    """config.json (`describe(config, **meta)`) and norm_stats.npz, each atomically -> config.json's content."""
    meta = describe(config, **meta)
    io.write_json(os.path.join(workdir, CONFIG), meta)
    io.write_npz(os.path.join(workdir, STATS), normalizer.to_arrays())
    return meta


def read_meta(workdir: str) -> dict:
    """The whole of config.json; a missing or corrupt file raises a one-line ValueError."""
    path = os.path.join(workdir, CONFIG)
    if not os.path.exists(path):
        raise ValueError(f"no trained run at {workdir}: {path} is missing (written by experiments.train)")
    try:
        with open(path) as f:
            meta = json.load(f)
        meta["config"] = ml_collections.ConfigDict(meta["config"])
        return meta
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read run config {path}: {type(e).__name__}: {str(e)[:200]}") from None


def read_config(workdir: str) -> ml_collections.ConfigDict:
    return read_meta(workdir)["config"]


def read_normalizer(path: str) -> Normalizer:
    try:
        with np.load(path, allow_pickle=False) as f:
            return Normalizer.from_arrays({k: f[k] for k in f.files})
    except FileNotFoundError:
        raise ValueError(f"normalisation statistics {path} are missing") from None
    except Exception as e:  # zip / format errors, object arrays (not read without pickle), bad keys
        reason = "not a file of plain numeric arrays" if "pickle" in str(e) else f"{type(e).__name__}: {e}"
        raise ValueError(f"cannot read normalisation statistics {path}: {reason}") from None


def open_manager(directory: str, options: ocp.CheckpointManagerOptions) -> ocp.CheckpointManager:
    """An orbax CheckpointManager; unreadable checkpoint metadata raises a one-line ValueError."""
    try:
        mgr = ocp.CheckpointManager(directory, options=options)
        mgr.all_steps()
        return mgr
    except Exception as e:
        raise ValueError(f"cannot open checkpoints in {directory}: {first_line(e)}") from None


def first_line(e: BaseException, limit: int = 240) -> str:
    """'Type: message' of the innermost cause of `e` (orbax wraps TensorStore's error, which names
    the unreadable file, in a generic one), its first line cut at a word boundary."""
    while (e.__cause__ or e.__context__) is not None and str(e.__cause__ or e.__context__).strip():
        e = e.__cause__ or e.__context__
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    if len(text) > limit:
        text = text[:limit].rsplit(" ", 1)[0] + " ..."
    return f"{type(e).__name__}: {text}"


def restore(mgr: ocp.CheckpointManager, step: int, target):
    """Restores `state` of checkpoint `step` into the structure and shardings of `target` (a
    resumed TrainState); a missing or corrupt checkpoint raises a one-line ValueError naming it."""
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
    try:
        out = mgr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract)))
    except Exception as e:
        raise ValueError(f"cannot restore checkpoint step {step} in {mgr.directory}: {first_line(e)}") from None
    return out["state"]


def _on_this_process(path: str) -> ocp.args.StandardRestore:
    """Restores every array of the checkpoint item at `path` onto this process's first device:
    the checkpoint names the devices that saved it, which a process of a multi-process run may
    not have (each process then holds its own copy, as `distributed.put` expects)."""
    from etils import epath

    here = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    meta = ocp.StandardCheckpointHandler().metadata(epath.Path(path))
    return ocp.args.StandardRestore(jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=here), meta))


def load(workdir: str, weights: str = "", step: int | None = None):
    """-> (config, env, policy, params, step) of the run in `workdir`: `weights` "ema" or "params"
    (default: the run's eval.weights), its latest checkpoint unless `step` is given. Missing or
    corrupt files raise a one-line ValueError naming them."""
    config = read_config(workdir)
    weights = weights or config.eval.weights
    if weights not in WEIGHTS:
        raise ValueError(f"unknown weights {weights!r}; valid: {list(WEIGHTS)}")
    norm = read_normalizer(os.path.join(workdir, STATS))
    env = make_env(config)
    policy = policies.make(config.policy, norm, env.action_size)
    ckpt_dir = os.path.join(os.path.abspath(workdir), CHECKPOINTS)
    if not os.path.isdir(ckpt_dir):
        raise ValueError(f"no checkpoints in {workdir} ({ckpt_dir} is missing)")
    steps = ocp.utils.checkpoint_steps(ckpt_dir)
    if not steps:
        raise ValueError(f"no checkpoints in {ckpt_dir}")
    step = max(steps) if step is None else step
    if step not in steps:
        raise ValueError(f"no checkpoint at step {step} in {ckpt_dir}; have {sorted(steps)}")
    try:
        with ocp.Checkpointer(ocp.StandardCheckpointHandler()) as checkpointer:
            path = os.path.join(ckpt_dir, str(step), "state")
            if jax.process_count() > 1:
                state = checkpointer.restore(path, args=_on_this_process(path))
            else:  # onto the devices it names (falling back to the default one)
                state = checkpointer.restore(path)
    except Exception as e:
        raise ValueError(f"cannot restore checkpoint step {step} in {ckpt_dir}: {first_line(e)}") from None
    key = weights_key(weights)
    if not isinstance(state, dict) or key not in state:
        raise ValueError(f"checkpoint step {step} in {ckpt_dir} holds no {key!r}")
    return config, env, policy, jax.tree.map(jax.numpy.asarray, state[key]), step


def export(policy_dir: str, workdir: str, step: int | None = None) -> dict:
    """Writes the evaluation weights (the run's eval.weights) of `policy_dir`'s checkpoint `step`
    (default: the latest) as a self-contained run folder `workdir` (must not exist): config.json
    (naming the run and step it came from), norm_stats.npz and checkpoints/<step>/, no optimizer
    state; built in a temporary folder beside it and renamed at the end, so a failure leaves
    nothing. -> {"step", "weights", "bytes"}."""
    if os.path.exists(workdir):
        raise ValueError(f"{workdir} exists; choose a new folder")
    meta = read_meta(policy_dir)
    weights = meta["config"].eval.weights
    _, _, _, params, step = load(policy_dir, weights, step)
    exported = {"workdir": io.portable(os.path.abspath(policy_dir)), "step": int(step), "weights": weights}
    meta = dict(meta, config=meta["config"].to_dict(), exported_from=exported)
    size = _write_folder(workdir, meta, read_normalizer(os.path.join(policy_dir, STATS)), params, int(step), weights)
    return {"step": int(step), "weights": weights, "bytes": size}


def write_run(workdir: str, config: ml_collections.ConfigDict, normalizer: Normalizer, params, **meta) -> int:
    """A run folder made from parameters (e.g. imported ones) rather than by training: config.json
    (`describe(config, **meta)`), norm_stats.npz and checkpoint 0 holding `params` as the run's
    eval.weights; atomic as `export`, `workdir` must not exist. -> its size in bytes."""
    if os.path.exists(workdir):
        raise ValueError(f"{workdir} exists; choose a new folder")
    return _write_folder(workdir, describe(config, **meta), normalizer, params, 0, config.eval.weights)


def _write_folder(workdir: str, meta: dict, normalizer: Normalizer, params, step: int, weights: str) -> int:
    """config.json, norm_stats.npz and checkpoints/<step>/ {weights_key(weights): params}, built
    in a temporary folder beside `workdir` and renamed onto it -> the folder's size in bytes."""
    import shutil
    import tempfile

    parent = os.path.dirname(os.path.abspath(workdir))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="." + os.path.basename(workdir) + ".", dir=parent)
    try:
        io.write_json(os.path.join(tmp, CONFIG), meta)
        io.write_npz(os.path.join(tmp, STATS), normalizer.to_arrays())
        with ocp.CheckpointManager(os.path.join(tmp, CHECKPOINTS)) as mgr:
            mgr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave({weights_key(weights): params})))
            mgr.wait_until_finished()
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a run folder is meant to be shared
        os.replace(tmp, workdir)
    finally:
        if os.path.exists(tmp):
            shutil.rmtree(tmp)
    return sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(workdir) for f in fs)
