"""Push-T in MJX, in gym-pusht 0.1.8's units and conventions.

A kinematic disc (radius 15 px) follows a target position through gym-pusht's PD law
`acc = kp (a - p) - kv v`, integrated at dt = 0.01 s, 10 substeps per 10 Hz control step. It
pushes a T (mass 1, centre of gravity (0, 45), moment 3000) that loses all velocity every
substep (pymunk damping 0), i.e. moves quasi-statically; walls keep the T inside the
workspace. The goal is the T at (256, 256, pi/4); coverage > 0.95 is success and ends the
episode.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import ml_collections
import mujoco
from mujoco import mjx

from envs.base import Env, State, apply_overrides, nan_guard
from envs.pusht import geometry, render

_XML = os.path.join(os.path.dirname(__file__), "pusht.xml")
# keypoints: gym-pusht's 8 corners + agent [18]; dp_keypoints: Diffusion Policy's pusht_lowdim,
# its 9 block keypoints + agent [20]
OBS_TYPES = ("state", "keypoints", "dp_keypoints", "pixels", "pixels_agent_pos")
# qpos / qvel layout of pusht.xml.
BLOCK = slice(0, 3)  # x, y, angle of the T's body origin
AGENT = slice(3, 5)  # x, y of the disc


def default_config() -> ml_collections.ConfigDict:
    config = ml_collections.ConfigDict()
    config.obs_type = "state"
    config.n_substeps = 10  # physics steps of 0.01 s per control step (10 Hz)
    config.kp = 100.0
    config.kv = 20.0
    config.success_threshold = 0.95
    config.episode_length = 300  # steps per episode, applied by the rollout (or a brax EpisodeWrapper), not the task
    config.image_size = 96
    config.render_supersample = 2
    # Speed knobs (benchmarks/env_throughput.py measures them): constraint-solver iterations,
    # and how many of the substeps XLA unrolls into one loop body.
    config.solver_iterations = 1
    config.ls_iterations = 3
    config.substep_unroll = 1
    # gym-pusht's reset distribution: agent U{50..449}^2, block U{100..399}^2, angle U(-pi, pi).
    config.agent_range = (50, 450)
    config.block_range = (100, 400)
    config.lock()
    return config


class PushT(Env):
    """`envs.load("pusht", obs_type=...)`. Action: target agent position [2] in [0, 512]^2 px."""

    obs_types = OBS_TYPES

    def __init__(self, **overrides):
        config = apply_overrides(default_config(), overrides, "pusht")
        super().__init__(config, mujoco.MjModel.from_xml_path(_XML))
        self._dt_physics = float(self.mj_model.opt.timestep)

    @classmethod
    def default_config(cls) -> ml_collections.ConfigDict:
        return default_config()

    @property
    def action_size(self) -> int:
        return 2

    # ---- physics -------------------------------------------------------------------------

    def _physics_step(self, data: mjx.Data, agent_vel: jax.Array) -> mjx.Data:
        """One 0.01 s substep with the T at rest and the agent moving at `agent_vel` [2]."""
        p = data.qpos[AGENT]
        data = data.replace(qvel=data.qvel.at[BLOCK].set(0.0).at[AGENT].set(agent_vel))
        data = mjx.step(self.mjx_model, data)
        # A pymunk kinematic body ignores contacts: restore its exact motion p += v dt.
        return data.replace(
            qpos=data.qpos.at[AGENT].set(p + agent_vel * self._dt_physics),
            qvel=data.qvel.at[AGENT].set(agent_vel),
        )

    def _control_step(self, data: mjx.Data, action: jax.Array) -> mjx.Data:
        cfg, dt = self.config, self._dt_physics

        def substep(data, _):
            p, v = data.qpos[AGENT], data.qvel[AGENT]
            v = v + (cfg.kp * (action - p) - cfg.kv * v) * dt
            return self._physics_step(data, v), None

        data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps,
                               unroll=self.config.substep_unroll)
        return data

    # ---- observation, reward -------------------------------------------------------------

    def block_pose(self, data: mjx.Data) -> jax.Array:
        """[3]: the T's body origin and angle, as gym-pusht's `block.position, block.angle`."""
        return data.qpos[BLOCK]

    def agent_pos(self, data: mjx.Data) -> jax.Array:
        return data.qpos[AGENT]

    def draw_states(self, states, size: int = 256, initial_state=None, camera=None) -> list:
        """states [T, 5] (agent xy, block pose) -> T uint8 frames [size, size, 3] from the JAX
        rasteriser (`envs.pusht.render`, gym-pusht's look); no camera or initial state applies."""
        import numpy as np

        draw = jax.jit(jax.vmap(lambda s: render.render(s[:2], s[2:5], size, 2)))
        return list(np.asarray(draw(np.asarray(states, np.float32))))

    def state_vector(self, data: mjx.Data) -> jax.Array:
        """[5]: agent x, y and the T's x, y, angle (unwrapped): enough to re-render or replay."""
        return jnp.concatenate([self.agent_pos(data), self.block_pose(data)])

    def _obs(self, data: mjx.Data):
        agent, pose = self.agent_pos(data), self.block_pose(data)
        obs_type = self.config.obs_type
        if obs_type == "state":
            angle = jnp.mod(pose[2], 2 * jnp.pi)  # gym-pusht reports angle % 2pi
            return jnp.concatenate([agent, pose[:2], angle[None]]).astype(jnp.float32)
        if obs_type in ("keypoints", "dp_keypoints"):
            kps = geometry.keypoints(pose) if obs_type == "keypoints" else geometry.dp_keypoints(pose)
            return jnp.concatenate([kps.reshape(-1), agent]).astype(jnp.float32)
        img = render.render(agent, pose, self.config.image_size, self.config.render_supersample)
        if obs_type == "pixels":
            return img
        return {"pixels": img, "agent_pos": agent.astype(jnp.float32)}

    def _finish(self, data: mjx.Data, info: dict, is_nan: jax.Array) -> State:
        cov = geometry.coverage(self.block_pose(data))
        success = (cov > self.config.success_threshold) & ~is_nan
        reward = jnp.where(is_nan, 0.0, jnp.clip(cov / self.config.success_threshold, 0.0, 1.0))
        metrics = {
            "coverage": cov.astype(jnp.float32),
            "success": success.astype(jnp.float32),
            "nan": is_nan.astype(jnp.float32),
        }
        done = (success | is_nan).astype(jnp.float32)
        return State(data=data, obs=self._obs(data), reward=reward.astype(jnp.float32), done=done,
                     metrics=metrics, info=info)

    # ---- the contract --------------------------------------------------------------------

    def reset(self, rng: jax.Array) -> State:
        rng, k1, k2, k3 = jax.random.split(rng, 4)
        lo, hi = self.config.agent_range
        agent = jax.random.randint(k1, (2,), lo, hi)
        lo, hi = self.config.block_range
        block = jax.random.randint(k2, (2,), lo, hi)
        angle = jax.random.uniform(k3, (1,), minval=-jnp.pi, maxval=jnp.pi)
        init = jnp.concatenate([agent.astype(jnp.float32), block.astype(jnp.float32), angle])
        return self.reset_to(rng, init)

    def perturb_init(self, init_state: jax.Array, dxy: jax.Array, dyaw: jax.Array) -> jax.Array:
        """The block moved by dxy [2] px and turned by dyaw rad (the agent stays); for
        `envs.noise.InitPerturbation`."""
        return init_state.at[2:4].add(dxy).at[4].add(dyaw)

    def reset_to(self, rng: jax.Array, init_state: jax.Array) -> State:
        """Starts from `[agent_x, agent_y, block_x, block_y, angle]`, as gym-pusht's
        `reset(options={"reset_to_state": ...})`: with its quirk of setting the block's position
        before its angle, so the T turns about its centre of gravity and the reported position
        moves ([.., 350, 300, 0.3] reads (363.3, 302.0, 0.3)); then one physics substep, which
        lets a wall push out a T that was placed inside it."""
        init_state = jnp.asarray(init_state, jnp.float32)
        if init_state.shape != (5,):
            raise ValueError(
                f"pusht reset_to expects [agent_x, agent_y, block_x, block_y, angle] of shape (5,), "
                f"got shape {init_state.shape}"
            )
        agent, block_xy, angle = init_state[:2], init_state[2:4], init_state[4]
        cog = jnp.asarray(geometry.COG)
        origin = block_xy + cog - geometry.rotation(angle) @ cog
        qpos = jnp.concatenate([origin, angle[None], agent])
        data = mjx.make_data(self.mjx_model)
        data = data.replace(qpos=qpos, qvel=jnp.zeros_like(data.qvel))
        new = self._physics_step(data, jnp.zeros(2))
        new, is_nan = nan_guard(data, new)
        return self._finish(new, {"rng": rng, "init_state": init_state}, is_nan)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (2,):
            raise ValueError(f"pusht action must have shape (2,) (target x, y in px), got {action.shape}")
        new = self._control_step(state.data, action)
        new, is_nan = nan_guard(state.data, new)
        # A NaN ends the episode as a failure; the last finite state is kept.
        is_nan = is_nan | (state.metrics["nan"] > 0)
        return self._finish(new, state.info, is_nan)
