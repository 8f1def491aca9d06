"""ACT's insertion task: the right arm brings a peg into the socket that the left arm holds."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from mujoco import mjx

from envs.aloha.base import AlohaEnv

SOCKET_WALLS = ("socket-1", "socket-2", "socket-3", "socket-4")


class Insertion(AlohaEnv):
    """`envs.load("aloha_insertion")`. Reward stages (ACT): 1 both grippers touch their object
    (right: the peg, left: the socket), 2 both lifted off the table, 3 the peg touches the socket
    off the table, 4 the peg touches the pin (success). Peg x ~ U[0.1, 0.2], socket
    x ~ U[-0.2, -0.1], both y ~ U[0.4, 0.6], z 0.05."""

    xml = "insertion.xml"
    object_joints = ("red_peg_joint", "blue_socket_joint")
    # 4 ms x 5: the expert succeeds as often as with 2 ms x 10 (1000 resets, benchmarks/RESULTS.md) at
    # half the physics cost per control step.
    physics = (0.004, 5)

    def sample_object_qpos(self, rng: jax.Array) -> jax.Array:
        k1, k2 = jax.random.split(rng)
        peg = jax.random.uniform(k1, (2,), minval=jnp.array([0.1, 0.4]), maxval=jnp.array([0.2, 0.6]))
        socket = jax.random.uniform(k2, (2,), minval=jnp.array([-0.2, 0.4]), maxval=jnp.array([-0.1, 0.6]))
        rest = jnp.array([0.05, 1.0, 0.0, 0.0, 0.0])
        return jnp.concatenate([peg, rest, socket, rest])

    def stage(self, data: mjx.Data) -> jax.Array:
        t = lambda a, b: self.touching(data, a, b)
        # ACT counts the right arm's right finger on the peg and the left arm's left finger on
        # the socket (here: its side walls, the only ones the pads can reach).
        right = t("red_peg", "right/right_pad")
        left = t("socket-3", "left/left_pad") | t("socket-4", "left/left_pad")
        peg_table = t("red_peg", "table")
        socket_table = t("socket-1", "table") | t("socket-2", "table") | t("socket-3", "table") | t("socket-4", "table")
        peg_socket = t("red_peg", "socket-1") | t("red_peg", "socket-2") | t("red_peg", "socket-3") | t("red_peg", "socket-4")
        pin = t("red_peg", "pin")
        lifted = ~peg_table & ~socket_table
        stage = jnp.where(left & right, 1, 0)
        stage = jnp.where(left & right & lifted, 2, stage)
        stage = jnp.where(peg_socket & lifted, 3, stage)
        stage = jnp.where(pin, 4, stage)
        return stage
