"""Episode length, auto-reset and batching, kept outside the tasks.

Each wrapper has the task's interface (`reset`, `step`, sizes, `mj_model`) and forwards what it
does not change, so they stack: `VmapWrapper(AutoResetWrapper(EpisodeWrapper(env, 300)))`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import Env, State


class Wrapper:
    def __init__(self, env):
        self.env = env

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action)

    def __getattr__(self, name):
        # Sizes, dt, mj_model, task-specific helpers: those of the wrapped env.
        return getattr(self.env, name)

    @property
    def unwrapped(self) -> Env:
        return self.env.unwrapped


class EpisodeWrapper(Wrapper):
    """Ends an episode after `episode_length` control steps.

    info["steps"] counts control steps; info["truncation"] is 1.0 when the time limit (rather
    than the task) ended it.
    """

    def __init__(self, env, episode_length: int):
        super().__init__(env)
        if episode_length < 1:
            raise ValueError(f"episode_length must be >= 1, got {episode_length}")
        self.episode_length = int(episode_length)

    def reset(self, rng):
        state = self.env.reset(rng)
        info = dict(state.info, steps=jnp.zeros((), jnp.int32), truncation=jnp.zeros(()))
        return state.replace(info=info)

    def step(self, state, action):
        steps = state.info["steps"] + 1
        state = self.env.step(state, action)
        out_of_time = steps >= self.episode_length
        truncation = jnp.where(out_of_time & (state.done == 0), 1.0, 0.0)
        done = jnp.maximum(state.done, out_of_time.astype(state.done.dtype))
        info = dict(state.info, steps=steps, truncation=truncation)
        return state.replace(done=done, info=info)


class AutoResetWrapper(Wrapper):
    """Restarts a finished episode from its stored first state (brax's convention).

    The step that ends an episode reports that transition's reward and done = 1, but returns
    the first state's data and observation, so the next step starts the new episode. Needs a
    scalar (unbatched) env; put it inside `VmapWrapper`.
    """

    def reset(self, rng):
        state = self.env.reset(rng)
        info = dict(state.info, first_data=state.data, first_obs=state.obs)
        return state.replace(info=info)

    def step(self, state, action):
        state = self.env.step(state, action)
        done = state.done > 0

        def pick(first, cur):
            return jnp.where(done, first, cur)

        data = jax.tree.map(pick, state.info["first_data"], state.data)
        obs = jax.tree.map(pick, state.info["first_obs"], state.obs)
        info = dict(state.info)
        if "steps" in info:
            info["steps"] = jnp.where(done, 0, info["steps"])
        return state.replace(data=data, obs=obs, info=info)


class VmapWrapper(Wrapper):
    """Batches reset/step over a leading axis: reset takes `[batch, 2]` keys (or one key and
    `batch_size`), step takes actions `[batch, action_size]`."""

    def __init__(self, env, batch_size: int | None = None):
        super().__init__(env)
        self.batch_size = batch_size

    def reset(self, rng):
        if self.batch_size is not None and rng.ndim == 1:
            rng = jax.random.split(rng, self.batch_size)
        return jax.vmap(self.env.reset)(rng)

    def step(self, state, action):
        return jax.vmap(self.env.step)(state, action)
