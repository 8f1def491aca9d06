"""The scripted insertion expert (`envs.aloha.insertion`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aloha_jax.experts.aloha.base import C60, Plan, S60, ScriptedAlohaExpert, frame


class InsertionExpert(ScriptedAlohaExpert):
    """ACT's insertion script: each arm picks its object at a 60-degree pitch (left: the socket
    by its side walls, right: the peg), both lift them to a meeting point and push the peg into
    the socket until it touches the pin."""

    STRATEGIES = ("bimanual",)
    PHASES = ("approach", "grasp", "transport", "insert", "hold")
    REGRASP_PHASE = "transport"
    # Tool point above each object's centre at the grasp (the same for both). At 4 mm the
    # pitched pads reach below the table top: with pad-table contact they are stopped there, the
    # peg ends up low in the fingers and 13 of 30 insertions miss; 16 mm keeps the pads clear.
    grasp_height = 0.016

    def _plans(self, object_qpos, rng):
        k1, k2, k3 = jax.random.split(rng, 3)
        v = self.variation
        speed = 1.0 + v * jax.random.uniform(k1, (), minval=-0.1, maxval=0.1)
        meet = jnp.array([0.0, 0.5, 0.15]) + v * jax.random.uniform(k2, (3,), minval=-0.02, maxval=0.02)
        jitter = v * jax.random.uniform(k3, (2, 3), minval=-0.002, maxval=0.002) * jnp.array([1.0, 1.0, 0.0])
        # Resting heights: the peg's centre 1 cm above the table, the socket's 2.2 cm. Both
        # are taken grasp_height above their centre, so at the meeting point they line up.
        peg = object_qpos[0:3].at[2].set(0.01) + jitter[0]
        socket = object_qpos[7:10].at[2].set(0.022) + jitter[1]
        grasp = jnp.array([0.0, 0.0, self.grasp_height])
        above = jnp.array([0.0, 0.0, 0.08])
        r_right = frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])
        r_left = frame([C60, 0.0, -S60], [0.0, 1.0, 0.0])
        (pl, rl), (pr, rr) = self.start_pose
        scale = self._scale(speed)
        times = scale([0, 120, 170, 220, 285, 340, 400])
        dx = lambda x: jnp.array([x, 0.0, 0.0])
        right = Plan(
            times=times,
            pos=jnp.stack([pr, peg + above, peg + grasp, peg + grasp, meet + dx(0.1), meet + dx(0.045),
                           meet + dx(0.045)]),
            rot=jnp.stack([rr] + [r_right] * 6),
            grip=jnp.array([0, 1, 1, 0, 0, 0, 0], jnp.float32),
        )
        left = Plan(
            times=times,
            pos=jnp.stack([pl, socket + above, socket + grasp, socket + grasp, meet + dx(-0.1),
                           meet + dx(-0.045), meet + dx(-0.045)]),
            rot=jnp.stack([rl] + [r_left] * 6),
            grip=jnp.array([0, 1, 1, 0, 0, 0, 0], jnp.float32),
        )
        return (left, right), scale([0, 170, 220, 285, 340])
