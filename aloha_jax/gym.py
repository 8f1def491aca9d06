"""A Gymnasium face for evaluation loops written against gym-pusht / gym-aloha (e.g. LeRobot's):
`make("pusht", num_envs=N, obs_type=...)` returns a `gymnasium.vector.VectorEnv` whose N episodes
are the batched MJX env, one jitted call per step, NumPy in and out.

Observation and action spaces carry gym-pusht 0.1.8's / gym-aloha 0.1.5's names, shapes and
dtypes:
- pusht, obs_type "state": float64 [5] (agent x, y, block x, y, angle mod 2 pi);
  "environment_state_agent_pos": {"environment_state": float64 [16] (the T's 8 keypoints),
  "agent_pos": float64 [2]}; "pixels": uint8 [96, 96, 3]; "pixels_agent_pos": {"pixels",
  "agent_pos"}. Action: float32 [2] target agent position in [0, 512] px. 300 steps an episode.
- aloha_transfer_cube (and the other ALOHA tasks), obs_type "environment_state_agent_pos":
  {"agent_pos": float64 [14] (joint positions, gripper normalised), "environment_state":
  float64 [object pose]}; "state": float64 [14 + 14 + object] (positions, velocities, object).
  Action: float32 [14] joint-position targets, Box(-1, 1) as gym-aloha declares. 400 steps.
info: "is_success" [N] bool, "coverage" (Push-T) [N]; `final_info`-free NEXT_STEP autoreset, as
gymnasium >= 1.0: the step after an episode ends resets that env (its action is ignored, reward
0) and returns the first observation of the new episode.
"""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

import envs

_PUSHT_OBS = {  # gymnasium obs_type -> the env's obs_type
    "state": "state", "environment_state_agent_pos": "keypoints", "pixels": "pixels",
    "pixels_agent_pos": "pixels_agent_pos",
}
_ALOHA_OBS = {"environment_state_agent_pos": "qpos_object", "state": "state", "pixels": "pixels",
              "pixels_agent_pos": "pixels_agent_pos"}
TASKS = {  # LeRobot's Push-T wording; ACT's task descriptions for ALOHA
    "pusht": "Push the T-shaped block onto the T-shaped target.",
    "aloha_transfer_cube": "Pick up the cube with the right arm and transfer it to the left arm.",
    "aloha_insertion": "Pick up the socket and the peg and insert the peg into the socket.",
    "aloha_transport_place": "Carry the object to the goal region and place it there.",
}


def make(name: str, num_envs: int = 1, obs_type: str = "", seed: int | None = None, **overrides) -> "VectorEnv":
    """name: "pusht" or an ALOHA task (envs.ALL_ENVS); obs_type: as gym-pusht / gym-aloha name
    them (default: "state" for Push-T, "environment_state_agent_pos" for ALOHA); overrides: the
    task's config entries (envs.load). A ValueError names what is unknown and what is valid."""
    if name not in envs.ALL_ENVS:
        raise ValueError(f"unknown env {name!r}; valid: {sorted(envs.ALL_ENVS)}")
    table = _PUSHT_OBS if name == "pusht" else _ALOHA_OBS
    obs_type = obs_type or ("state" if name == "pusht" else "environment_state_agent_pos")
    if obs_type not in table:
        raise ValueError(f"obs_type {obs_type!r} is not one of {name}'s: {sorted(table)}")
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    env = envs.load(name, obs_type=table[obs_type], **overrides)
    return VectorEnv(env, name, obs_type, num_envs, seed)


def _spaces(name: str, obs_type: str, env) -> tuple[spaces.Space, spaces.Space]:
    """The single env's (observation space, action space), as gym-pusht / gym-aloha declare them."""
    if name == "pusht":
        agent = spaces.Box(0.0, 512.0, (2,), np.float64)
        size = int(env.config.image_size)
        pixels = spaces.Box(0, 255, (size, size, 3), np.uint8)
        obs = {"state": spaces.Box(np.zeros(5), np.array([512, 512, 512, 512, 2 * np.pi]), dtype=np.float64),
               "environment_state_agent_pos": spaces.Dict({
                   "environment_state": spaces.Box(0.0, 512.0, (16,), np.float64), "agent_pos": agent}),
               "pixels": pixels,
               "pixels_agent_pos": spaces.Dict({"pixels": pixels, "agent_pos": agent})}[obs_type]
        return obs, spaces.Box(0.0, 512.0, (2,), np.float32)
    if obs_type in ("pixels", "pixels_agent_pos"):  # gym-aloha: {camera: image} (+ agent_pos)
        h, w = env.config.image_size
        pixels = spaces.Dict({c: spaces.Box(0, 255, (h, w, 3), np.uint8) for c in env.config.cameras})
        obs = pixels if obs_type == "pixels" else spaces.Dict(
            {"pixels": pixels, "agent_pos": spaces.Box(-1000.0, 1000.0, (14,), np.float64)})
        return obs, spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
    size = int(np.prod(env.observation_size))
    if obs_type == "state":
        obs = spaces.Box(-np.inf, np.inf, (size,), np.float64)
    else:
        obs = spaces.Dict({"agent_pos": spaces.Box(-1000.0, 1000.0, (14,), np.float64),
                           "environment_state": spaces.Box(-np.inf, np.inf, (size - 14,), np.float64)})
    return obs, spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)


class VectorEnv(gymnasium.vector.VectorEnv):
    """N episodes of an `envs` task in one jitted step (see the module docstring)."""

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, env, name: str, obs_type: str, num_envs: int, seed: int | None = None):
        self.env, self.name, self.obs_type, self.num_envs = env, name, obs_type, num_envs
        self.single_observation_space, self.single_action_space = _spaces(name, obs_type, env)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        self.max_episode_steps = int(env.config.episode_length)
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / env.dt)))
        self._key = jax.random.PRNGKey(0 if seed is None else seed)
        self._reset = jax.jit(jax.vmap(env.reset))
        self._step = jax.jit(self._step_all)
        self._state = None
        self._t = np.zeros(num_envs, np.int64)
        self._ended = np.zeros(num_envs, bool)

    def get_attr(self, name: str) -> tuple:
        """Per-env attributes, as SyncVectorEnv answers them: `task` / `task_description` (the
        task's instruction), `_max_episode_steps`; evaluation loops such as LeRobot's ask for them."""
        values = {"task": TASKS.get(self.name, self.name), "task_description": TASKS.get(self.name, self.name),
                  "_max_episode_steps": self.max_episode_steps, "max_episode_steps": self.max_episode_steps}
        if name not in values:
            raise AttributeError(f"{type(self).__name__} has no per-env attribute {name!r}; valid: {sorted(values)}")
        return (values[name],) * self.num_envs

    def call(self, name: str, *args, **kwargs) -> tuple:
        """SyncVectorEnv's `call` for the attributes of `get_attr` (they take no arguments)."""
        return self.get_attr(name)

    def _step_all(self, state, action, restart, keys):
        """One control step of every episode; those in `restart` [N] start anew from keys [N, 2]."""
        stepped = jax.vmap(self.env.step)(state, action)
        fresh = jax.lax.cond(jnp.any(restart), lambda: jax.vmap(self.env.reset)(keys), lambda: stepped)
        pick = lambda new, old: jnp.where(restart.reshape(restart.shape + (1,) * (new.ndim - 1)), new, old)
        return jax.tree.map(pick, fresh, stepped)

    def _next_keys(self) -> jax.Array:
        self._key, sub = jax.random.split(self._key)
        return jax.random.split(sub, self.num_envs)

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """-> (obs, info) of N fresh episodes; `seed` (an int, or a list whose first entry counts,
        as vector loops pass one per env) re-seeds the stream of initial states; `options` are
        accepted and unused."""
        if seed is not None:
            self._key = jax.random.PRNGKey(int(seed[0] if isinstance(seed, (list, tuple, np.ndarray)) else seed))
        self._state = self._reset(self._next_keys())
        self._t[:] = 0
        self._ended[:] = False
        return self._observe(), self._info()

    def step(self, actions):
        """actions [N, A] -> (obs, rewards [N], terminations [N], truncations [N], info)."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, np.float32)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions have shape {actions.shape}, this env takes {self.action_space.shape}")
        restart = self._ended.copy()
        self._state = self._step(self._state, jnp.asarray(actions), jnp.asarray(restart), self._next_keys())
        self._t = np.where(restart, 0, self._t + 1)
        reward = np.where(restart, 0.0, np.asarray(self._state.reward, np.float64))
        terminated = ~restart & (np.asarray(self._state.done) > 0.5)
        truncated = ~restart & ~terminated & (self._t >= self.max_episode_steps)
        self._ended = terminated | truncated
        return self._observe(), reward, terminated, truncated, self._info()

    def _observe(self):
        obs = jax.device_get(self._state.obs)
        f64 = lambda a: np.asarray(a, np.float64)
        if self.name == "pusht":
            if self.obs_type == "environment_state_agent_pos":
                return {"environment_state": f64(obs[:, :16]), "agent_pos": f64(obs[:, 16:])}
            if self.obs_type == "pixels_agent_pos":
                return {"pixels": np.asarray(obs["pixels"]), "agent_pos": f64(obs["agent_pos"])}
            return np.asarray(obs) if self.obs_type == "pixels" else f64(obs)
        if self.obs_type == "environment_state_agent_pos":
            return {"agent_pos": f64(obs[:, :14]), "environment_state": f64(obs[:, 14:])}
        if self.obs_type == "pixels":
            return {c: np.asarray(v) for c, v in obs.items()}
        if self.obs_type == "pixels_agent_pos":
            return {"pixels": {c: np.asarray(v) for c, v in obs["pixels"].items()}, "agent_pos": f64(obs["agent_pos"])}
        return f64(obs)

    def _info(self) -> dict:
        m = jax.device_get(self._state.metrics)
        info = {"is_success": np.asarray(m["success"]) > 0.5}
        if "coverage" in m:
            info["coverage"] = np.asarray(m["coverage"], np.float64)
        return info

    def close_extras(self, **kwargs):
        self._state = None
