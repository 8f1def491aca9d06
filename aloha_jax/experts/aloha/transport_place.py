"""The scripted transport and place expert (`envs.aloha.transport_place`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.scipy.spatial.transform import Rotation

from aloha_jax.experts.aloha.base import C60, Plan, S60, ScriptedAlohaExpert, frame


class TransportPlaceExpert(ScriptedAlohaExpert):
    """Both arms take the bar by its ends (left end: left arm, pointing +x; right end: right
    arm, pointing -x; both at a 60-degree pitch), lift it, carry it over the goal region, set it
    down, let go and withdraw."""

    STRATEGIES = ("bimanual",)
    PHASES = ("approach", "grasp", "lift", "transport", "place", "release", "retreat")
    REGRASP_PHASE = "lift"
    # Near the goal (y ~ 0.33, 17 cm in front of the bases) a 0.3 weight lets the IK settle on a
    # compromise 2-3 cm short of the target; weighting position more reaches it exactly.
    ik_rot_weight = 0.1

    def _plans(self, object_qpos, rng):
        k1, k2 = jax.random.split(rng)
        v = self.variation
        speed = 1.0 + v * jax.random.uniform(k1, (), minval=-0.08, maxval=0.08)
        jitter = v * jax.random.uniform(k2, (3,), minval=-0.003, maxval=0.003) * jnp.array([1.0, 1.0, 0.0])
        bar = object_qpos[0:3].at[2].set(0.015) + jitter  # resting centre
        # a bar turned about the vertical (the task's bar_yaw_deg) is taken turned and set down straight
        turn = Rotation.from_quat(jnp.roll(object_qpos[3:7], -1)).as_matrix()  # MuJoCo quats are w first
        goal = jnp.concatenate([object_qpos[7:9], jnp.array([0.015])])
        grasp, above = jnp.array([0.0, 0.0, 0.004]), jnp.array([0.0, 0.0, 0.08])
        lift, set_down = jnp.array([0.0, 0.0, 0.12]), jnp.array([0.0, 0.0, 0.007])
        r_right = frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])
        r_left = frame([C60, 0.0, -S60], [0.0, 1.0, 0.0])
        (pl, rl), (pr, rr) = self.start_pose
        scale = self._scale(speed)
        times = scale([0, 100, 140, 180, 210, 290, 330, 350, 380, 400])
        grip = jnp.array([0, 1, 1, 0, 0, 0, 0, 1, 1, 1], jnp.float32)

        def arm(end, start_pos, start_rot, rot):
            at_bar, at_goal = bar + turn @ end, goal + end
            pos = jnp.stack([start_pos, at_bar + above, at_bar + grasp, at_bar + grasp, at_bar + lift,
                             at_goal + lift, at_goal + set_down, at_goal + set_down,
                             at_goal + set_down + above, at_goal + set_down + above])
            return Plan(times=times, pos=pos, rot=jnp.stack([start_rot] + [turn @ rot] * 4 + [rot] * 5), grip=grip)

        left = arm(jnp.array([-0.07, 0.0, 0.0]), pl, rl, r_left)
        right = arm(jnp.array([0.07, 0.0, 0.0]), pr, rr, r_right)
        return (left, right), scale([0, 140, 180, 210, 290, 350, 380])
