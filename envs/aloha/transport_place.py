"""Transport-and-place: both arms carry a bar across the table and set it inside a goal region."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from envs.aloha.base import AlohaEnv, footprint_inside, size_goal_region

BAR_HALF = np.array([0.1, 0.015, 0.015], np.float32)
GOAL_HALF = np.array([0.15, 0.04], np.float32)
MAX_GOAL_MOVE = 0.1  # m: a goal centre at most 15 cm off the table's centre line
MAX_NUDGE_SPEED = 1.0  # m/s


class TransportPlace(AlohaEnv):
    """`envs.load("aloha_transport_place")`.

    The bar (20 x 3 x 3 cm, 0.1 kg) starts at x ~ U[-0.05, 0.05], y ~ U[0.62, 0.70]; the goal
    region (30 x 8 cm) is centred at x ~ U[-0.05, 0.05], y ~ U[0.33, 0.36], so the bar travels
    at least 26 cm. init_state = bar qpos [7] + goal centre [2]; the observation ends with the
    goal centre. Stages: 1 both grippers touch the bar, 2 both hold it off the table, 3 it is
    above the goal region (its whole footprint inside, off the table), 4 placed: resting on the
    table wholly inside the region with both grippers released (success). `bar_yaw_deg` > 0 also
    turns the bar about the vertical by up to that many degrees (the adaptive-chunking seed's
    robustness test turns its objects by +-10 degrees); 0, the default, keeps it along x.
    `goal_half` is the placement tolerance: the region's half sizes in metres (default
    (0.15, 0.04), so a bar set down at the centre has 5 cm to spare along it and 2.5 cm across).

    Disturbances, off by default (0), for regimes where the plan made at a chunk's start goes
    stale (the closed-loop reactivity adaptive chunking and BID pay for):
    `goal_move` (m): the step after the bar is first lifted (stage 2) the goal region moves along
    x by d ~ U[goal_move / 2, goal_move] with a random sign (the BID paper's moving cup); the
    observation's goal centre and the cameras' region move with it.
    `nudge_speed` (m/s): the bar gets one horizontal velocity kick of this speed in a random
    direction, 0 to 9 steps (drawn per episode) after it first comes above the goal (stage 3), as
    an object that slips in the grasp during placement.
    """

    xml = "transport_place.xml"
    object_joints = ("bar_joint",)
    rest_speed = 0.02  # m/s: below this the bar counts as at rest

    @classmethod
    def default_config(cls):
        config = super().default_config()
        with config.unlocked():
            config.bar_yaw_deg = 0.0  # the bar's initial yaw ~ U[-this, this] degrees
            config.goal_half = tuple(float(h) for h in GOAL_HALF)  # the goal region's half sizes (m)
            config.goal_move = 0.0  # m: the goal moves by up to this along x once the bar is lifted
            config.nudge_speed = 0.0  # m/s: one kick of the bar above the goal
        return config

    def _edit_spec(self, spec, config) -> None:
        size_goal_region(spec, "transport_place", config.goal_half, BAR_HALF, "bar")
        if not 0.0 <= config.goal_move <= MAX_GOAL_MOVE:
            raise ValueError(f"transport_place goal_move {config.goal_move}: expected metres in [0, {MAX_GOAL_MOVE}] "
                             f"(the region stays on the arms' side of the table)")
        if not 0.0 <= config.nudge_speed <= MAX_NUDGE_SPEED:
            raise ValueError(f"transport_place nudge_speed {config.nudge_speed}: expected m/s in [0, {MAX_NUDGE_SPEED}]")

    def _episode_info(self, rng):
        c, info = self.config, {}
        k_move, k_sign, k_dir, k_delay = jax.random.split(jax.random.fold_in(rng, 11), 4)
        if c.goal_move > 0:
            d = jax.random.uniform(k_move, (), minval=c.goal_move / 2, maxval=c.goal_move)
            info.update(goal_offset=jnp.stack([jnp.where(jax.random.bernoulli(k_sign), d, -d), 0.0]),
                        goal_moved=jnp.zeros((), bool))
        if c.nudge_speed > 0:
            theta = jax.random.uniform(k_dir, (), maxval=2 * jnp.pi)
            info.update(nudge_vel=c.nudge_speed * jnp.stack([jnp.cos(theta), jnp.sin(theta)]),
                        nudge_delay=jax.random.randint(k_delay, (), 0, 10), nudge_count=jnp.zeros((), jnp.int32))
        return info

    def _disturb(self, data, info):
        if "goal_offset" in info:
            move = (info["max_stage"] >= 2) & ~info["goal_moved"]
            data = data.replace(mocap_pos=data.mocap_pos.at[0, :2].add(jnp.where(move, info["goal_offset"], 0.0)))
            info = dict(info, goal_moved=info["goal_moved"] | move)
        if "nudge_vel" in info:
            above = info["max_stage"] >= 3
            kick = above & (info["nudge_count"] == info["nudge_delay"])
            dofs = self._object_dofs()[:2]
            data = data.replace(qvel=data.qvel.at[dofs].add(jnp.where(kick, info["nudge_vel"], 0.0)))
            info = dict(info, nudge_count=info["nudge_count"] + above.astype(jnp.int32))
        return data, info

    @property
    def init_state_size(self) -> int:
        return 9

    def sample_object_qpos(self, rng: jax.Array) -> jax.Array:
        k1, k2 = jax.random.split(rng)
        bar = jax.random.uniform(k1, (2,), minval=jnp.array([-0.05, 0.62]), maxval=jnp.array([0.05, 0.70]))
        goal = jax.random.uniform(k2, (2,), minval=jnp.array([-0.05, 0.33]), maxval=jnp.array([0.05, 0.36]))
        # its own key stream, so the positions above stay those of the untilted task
        half = 0.5 * jnp.deg2rad(self.config.bar_yaw_deg) * jax.random.uniform(jax.random.fold_in(rng, 3), (),
                                                                                minval=-1.0, maxval=1.0)
        quat = jnp.stack([jnp.cos(half), 0.0, 0.0, jnp.sin(half)])
        return jnp.concatenate([bar, jnp.array([0.05]), quat, goal])

    def _place(self, data: mjx.Data, init_state: jax.Array) -> mjx.Data:
        data = super()._place(data, init_state)
        goal = jnp.concatenate([init_state[7:9], jnp.zeros(1)])
        return data.replace(mocap_pos=data.mocap_pos.at[0].set(goal))

    def goal_xy(self, data: mjx.Data) -> jax.Array:
        return data.mocap_pos[0, :2]

    def _state_obs(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([super()._state_obs(data), self.goal_xy(data)])

    def footprint_inside(self, data: mjx.Data) -> jax.Array:
        """Whether all of the bar's corners, projected on the table, lie in the goal region."""
        i = self._object_qpos
        return footprint_inside(data.qpos[i[:3]], data.qpos[i[3:7]], BAR_HALF, self.goal_xy(data), self.config.goal_half)

    def stage(self, data: mjx.Data) -> jax.Array:
        t = lambda a, b: self.touching(data, "bar", a) | self.touching(data, "bar", b)
        left = t("left/left_pad", "left/right_pad")
        right = t("right/left_pad", "right/right_pad")
        table = self.touching(data, "bar", "table")
        inside = self.footprint_inside(data)
        speed = jnp.linalg.norm(data.qvel[self._object_dofs()])
        stage = jnp.where(left & right, 1, 0)
        stage = jnp.where(left & right & ~table, 2, stage)
        stage = jnp.where(inside & ~table & (left | right), 3, stage)
        placed = inside & table & ~left & ~right & (speed < self.rest_speed)
        return jnp.where(placed, 4, stage)

    def _object_dofs(self):
        return self._translation_dofs("bar_joint")

