"""ACT's transfer-cube task: the right arm picks up a cube and hands it to the left arm."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from mujoco import mjx

from envs.aloha.base import AlohaEnv


class TransferCube(AlohaEnv):
    """`envs.load("aloha_transfer_cube")`. Reward stages (ACT): 1 the right gripper touches the
    cube, 2 it lifts it off the table, 3 the left gripper touches it, 4 the left gripper holds it
    off the table (success). Cube: half-size 0.02 m at x ~ U[0, 0.2], y ~ U[0.4, 0.6], z 0.05."""

    xml = "transfer_cube.xml"
    object_joints = ("red_box_joint",)
    # 4 ms x 5: the expert succeeds as often as with 2 ms x 10 (1000 resets, benchmarks/RESULTS.md) at
    # half the physics cost per control step.
    physics = (0.004, 5)

    def sample_object_qpos(self, rng: jax.Array) -> jax.Array:
        xy = jax.random.uniform(rng, (2,), minval=jnp.array([0.0, 0.4]), maxval=jnp.array([0.2, 0.6]))
        return jnp.concatenate([xy, jnp.array([0.05, 1.0, 0.0, 0.0, 0.0])])

    def stage(self, data: mjx.Data) -> jax.Array:
        # ACT counts the left arm's left finger and the right arm's right finger.
        left = self.touching(data, "red_box", "left/left_pad")
        right = self.touching(data, "red_box", "right/right_pad")
        table = self.touching(data, "red_box", "table")
        stage = jnp.where(right, 1, 0)
        stage = jnp.where(right & ~table, 2, stage)
        stage = jnp.where(left, 3, stage)
        stage = jnp.where(left & ~table, 4, stage)
        return stage
