"""The environment contract: a `State` pytree and the `Env` base class.

Every task is a single, unbatched episode (brax / MuJoCo Playground style): batch it with
`jax.vmap`. Episode length, auto-reset and batching are brax's wrappers
(`brax.envs.wrappers.training.wrap(env, episode_length)`), which take these envs as they are.
`reset` and `step` are pure: they return a new `State` and never touch their input.
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import io
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import ml_collections
import mujoco
from flax import struct

# mujoco-mjx prints "Failed to import warp" on its first import where its optional Warp backend is
# not installed (physics here is MJX's jax implementation; envs.cameras then renders with
# mujoco.Renderer), and a print cannot be switched off otherwise.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx


@struct.dataclass
class State:
    """One environment's state.

    data:    the `mjx.Data` being simulated.
    obs:     observation, an array `[observation_size]` or a dict of arrays.
    reward:  scalar float32.
    done:    scalar float32 (1.0 once the episode has ended: success, failure or time limit).
    metrics: dict of per-step scalars (e.g. "success", "coverage", "nan").
    info:    dict of per-episode bookkeeping ("rng", "init_state", task-specific carry such as
             ALOHA's "max_stage"); the step count lives in the rollout, not here.
    """

    data: mjx.Data
    obs: Any
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)

    @property
    def pipeline_state(self) -> mjx.Data:
        """Alias for `data`, the name brax's wrappers and agents use."""
        return self.data


def _replace(self, **updates) -> State:
    """A copy with fields replaced; `pipeline_state=` (brax's name) replaces `data`."""
    if "pipeline_state" in updates:
        updates["data"] = updates.pop("pipeline_state")
    return dataclasses.replace(self, **updates)


State.replace = _replace  # after the decorator, which installs its own replace


def apply_overrides(config: ml_collections.ConfigDict, overrides: Mapping[str, Any], what: str):
    """Returns a copy of `config` with `overrides` applied; unknown keys raise ValueError."""
    config = ml_collections.ConfigDict(config.to_dict())
    unknown = sorted(set(overrides) - set(config.keys()))
    if unknown:
        raise ValueError(
            f"unknown config key(s) {unknown} for {what}; valid keys: {sorted(config.keys())}"
        )
    with config.unlocked():
        for key, value in overrides.items():
            config[key] = value
    config.lock()
    return config


class Env(abc.ABC):
    """Base class of every task. Subclasses define `default_config`, `reset`, `step`, and the
    observation types they offer in `obs_types`."""

    obs_types: tuple[str, ...] = ("state",)
    # Shorter step limits whose success evaluations also report (another release's episode
    # length), beside success within the episode.
    success_within: tuple[int, ...] = ()

    def __init__(self, config: ml_collections.ConfigDict, mj_model: mujoco.MjModel):
        """Checks the shared config keys and applies the solver settings before MJX sees the model."""
        name = type(self).__name__
        if config.obs_type not in self.obs_types:
            raise ValueError(f"unknown obs_type {config.obs_type!r} for {name}; valid: {list(self.obs_types)}")
        if config.n_substeps < 1:
            raise ValueError(f"n_substeps must be >= 1, got {config.n_substeps}")
        if "timestep" in config:  # a coarser physics step, with fewer substeps per control step
            if config.timestep <= 0:
                raise ValueError(f"timestep must be > 0, got {config.timestep}")
            mj_model.opt.timestep = config.timestep
        mj_model.opt.iterations = config.solver_iterations
        mj_model.opt.ls_iterations = config.ls_iterations
        self._config = config
        self._mj_model = mj_model
        # On this process's first device: MJX's default, jax.devices()[0], is process 0's in a
        # multi-process run, where another process cannot read it.
        self._mjx_model = mjx.put_model(mj_model, device=jax.local_devices()[0])

    @classmethod
    @abc.abstractmethod
    def default_config(cls) -> ml_collections.ConfigDict:
        """The task's settings; `envs.load(name, **overrides)` may change any of them."""

    @abc.abstractmethod
    def reset(self, rng: jax.Array) -> State:
        """Samples an initial state. rng: a PRNG key."""

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State:
        """Advances one control step. action: `[action_size]`."""

    @property
    def config(self) -> ml_collections.ConfigDict:
        return self._config

    @property
    def mj_model(self) -> mujoco.MjModel:
        return self._mj_model

    @property
    def mjx_model(self) -> mjx.Model:
        return self._mjx_model

    @property
    def dt(self) -> float:
        """Seconds per control step."""
        return float(self._mj_model.opt.timestep) * self.n_substeps

    @property
    def n_substeps(self) -> int:
        return int(self._config.n_substeps)

    @property
    @abc.abstractmethod
    def action_size(self) -> int:
        ...

    @property
    def observation_size(self):
        """An int for flat observations, a shape tuple for an image, a dict of these for dicts."""
        obs = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs

        def size(x):
            return x.shape[0] if len(x.shape) == 1 else tuple(x.shape)

        return jax.tree.map(size, obs)

    @property
    def unwrapped(self) -> "Env":
        return self

    draw_camera: str | int = -1  # the camera `draw_states` films from by default (-1: MuJoCo's free camera)

    def draw_states(self, states, size: int = 256, initial_state=None, camera: str | int | None = None) -> list:
        """states [T, S] (`state_vector`s, qpos here) -> T uint8 frames [size, 4/3 size, 3] drawn by
        `mujoco.Renderer` (OpenGL: MUJOCO_GL=egl on a GPU machine, osmesa on a CPU one) from
        `camera` (default `draw_camera`); `initial_state` (optional) places the mocap bodies (e.g.
        a goal region) as the episode had them. A task with its own renderer overrides it."""
        import numpy as np

        model = self.mj_model
        data = mujoco.MjData(model)
        if initial_state is not None:
            first = jax.device_get(jax.jit(self.reset_to)(jax.random.PRNGKey(0), initial_state).data)
            data.mocap_pos[:] = np.asarray(first.mocap_pos)
            data.mocap_quat[:] = np.asarray(first.mocap_quat)
        renderer = mujoco.Renderer(model, size, size * 4 // 3 // 2 * 2)
        out = []
        try:
            for qpos in states:
                data.qpos[:] = qpos
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera=self.draw_camera if camera is None else camera)
                out.append(renderer.render().copy())
        finally:
            renderer.close()
        return out


def contacts(data: mjx.Data) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(geom1, geom2, dist), each [ncon]: the two geoms and the signed distance (< 0: penetrating)
    of every contact slot of `data`. mujoco-mjx keeps contacts in its private `data._impl.contact`;
    this is the one place that reads it, so that a change of that layout fails here, loudly
    (tests/test_env_contract.py), instead of as a wrong reward."""
    contact = getattr(getattr(data, "_impl", None), "contact", None)
    if contact is None or not all(hasattr(contact, f) for f in ("geom1", "geom2", "dist")):
        raise RuntimeError(f"mujoco-mjx {_mjx_version()} does not keep contacts in data._impl.contact "
                           "(geom1, geom2, dist); envs.base.contacts must follow its new layout")
    return contact.geom1, contact.geom2, contact.dist


def _mjx_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("mujoco-mjx")
    except metadata.PackageNotFoundError:
        return "(unknown version)"


def nan_guard(prev: mjx.Data, new: mjx.Data) -> tuple[mjx.Data, jax.Array]:
    """Keeps `prev` where the physics produced a non-finite state.

    Returns (data, is_nan): the episode is then marked failed by the caller, and the batch it
    belongs to carries on with finite numbers.
    """
    is_nan = ~(jnp.all(jnp.isfinite(new.qpos)) & jnp.all(jnp.isfinite(new.qvel)))
    data = jax.tree.map(lambda p, n: jnp.where(is_nan, p, n), prev, new)
    return data, is_nan
