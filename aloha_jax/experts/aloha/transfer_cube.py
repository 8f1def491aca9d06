"""The scripted transfer cube expert (`envs.aloha.transfer_cube`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aloha_jax.experts.aloha.base import C60, Plan, S60, ScriptedAlohaExpert, frame


class TransferCubeExpert(ScriptedAlohaExpert):
    """ACT's pick-and-transfer script: the right arm picks the cube at a 60-degree pitch and
    brings it to a meeting point; the left arm, fingers vertical, takes it over and pulls it
    away. `variation` (0..1) scales random speed changes and waypoint jitter."""

    STRATEGIES = ("right_to_left",)
    PHASES = ("approach", "grasp", "transport", "handover", "release", "retreat")
    REGRASP_PHASE = "transport"

    def _plans(self, object_qpos, rng):
        cube_xyz = object_qpos[:3]
        k1, k2, k3 = jax.random.split(rng, 3)
        v = self.variation
        speed = 1.0 + v * jax.random.uniform(k1, (), minval=-0.1, maxval=0.1)
        meet = jnp.array([0.0, 0.5, 0.25]) + v * jax.random.uniform(k2, (3,), minval=-0.02, maxval=0.02)
        jitter = v * jax.random.uniform(k3, (3,), minval=-0.005, maxval=0.005)
        cube = cube_xyz.at[2].set(0.02) + jitter.at[2].set(0.0)  # it has settled on the table
        r_pick = frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])  # pointing down at 60 deg towards -x
        r_meet = frame([1.0, 0.0, 0.0], [0.0, 0.0, 1.0])  # pointing +x, fingers close vertically
        (pl, rl), (pr, rr) = self.start_pose
        scale = self._scale(speed)
        right = Plan(
            times=scale([0, 90, 130, 170, 200, 220, 310, 340, 370, 400]),
            pos=jnp.stack([pr, cube + jnp.array([0, 0, 0.08]), cube + jnp.array([0, 0, 0.004]),
                           cube + jnp.array([0, 0, 0.004]), meet + jnp.array([0.05, 0, 0]), meet,
                           meet, meet, meet + jnp.array([0.1, 0, 0]), meet + jnp.array([0.1, 0, 0])]),
            rot=jnp.stack([rr] + [r_pick] * 9),
            grip=jnp.array([0, 1, 1, 0, 0, 0, 0, 1, 1, 1], jnp.float32),
        )
        left = Plan(
            times=scale([0, 100, 260, 290, 310, 340, 370, 400]),
            pos=jnp.stack([pl, meet + jnp.array([-0.1, 0, 0]), meet, meet, meet, meet,
                           meet + jnp.array([-0.1, 0, 0]), meet + jnp.array([-0.1, 0, 0])]),
            rot=jnp.stack([rl] + [r_meet] * 7),
            grip=jnp.array([0, 1, 1, 0, 0, 0, 0, 0], jnp.float32),
        )
        phase_times = scale([0, 130, 170, 260, 310, 340])
        return (left, right), phase_times
