"""The scripted flip and handover expert (`envs.aloha.flip_handover`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from aloha_jax.experts.aloha.base import C60, Plan, S60, ScriptedAlohaExpert, frame


def _rot_x(angle: float) -> jax.Array:
    """Rotation by `angle` rad about the world x axis (the cuboid's long axis in the flip task)."""
    c, s = float(np.cos(angle)), float(np.sin(angle))
    return jnp.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]], jnp.float32)


class FlipHandoverExpert(ScriptedAlohaExpert):
    """The adaptive-chunking paper's flip and handover, in five steps: the right arm picks the
    cuboid up by its right end (60-degree pitch) and brings it to a meeting point; the left arm
    takes the left end and turns the cuboid a quarter turn about the world x axis; the right arm
    takes it back, horizontally, and turns it another quarter (the marker now faces -y); the
    left takes it a third time, from above, and sets it down in the goal region. Each arm lets go
    once the other holds and backs off. Every grasp holds the cuboid `grasp_height` off its
    axis, towards the gripper (clear of the table when picking it up); each turn is about the
    turning gripper's tool point, so the later grasps follow where the turns leave the cuboid."""

    STRATEGIES = ("right_left_right_left",)
    PHASES = ("approach", "grasp", "lift", "handover", "turn", "handover_back", "turn_back", "handover_again",
              "place", "release", "retreat")
    REGRASP_PHASE = "lift"
    PLAN_STEPS = 600  # the task's episode
    ik_rot_weight = 0.1  # position first, as for transport and place (a long reach)
    grasp_offset = 0.03  # tool point from the cuboid's centre along its long axis, per end
    grasp_height = 0.012  # and off its axis: the pitched pads' lowest corner stays above the table

    def _plans(self, object_qpos, rng):
        from envs.aloha.flip_handover import GOAL_XY

        k1, k2, k3 = jax.random.split(rng, 3)
        v = self.variation
        speed = 1.0 + v * jax.random.uniform(k1, (), minval=-0.05, maxval=0.05)
        meet = jnp.array([0.0, 0.5, 0.22]) + v * jax.random.uniform(k2, (3,), minval=-0.02, maxval=0.02)
        jitter = v * jax.random.uniform(k3, (3,), minval=-0.003, maxval=0.003) * jnp.array([1.0, 1.0, 0.0])
        start = object_qpos[0:3].at[2].set(0.015) + jitter  # its centre, resting on the table
        goal = jnp.concatenate([jnp.asarray(GOAL_XY), jnp.array([0.015])])
        e, h = self.grasp_offset, self.grasp_height
        vec = lambda x, y, z: jnp.array([x, y, z], jnp.float32)
        up = lambda z: vec(0.0, 0.0, z)
        r0 = frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])  # right: pointing -x, 60 degrees down
        l0 = frame([C60, 0.0, -S60], [0.0, 1.0, 0.0])  # left: pointing +x, 60 degrees down
        r90, l90 = _rot_x(np.pi / 2) @ r0, _rot_x(-np.pi / 2) @ l0  # horizontal, each a quarter turn on
        back = lambda p, rot, d: p - d * rot[:, 0]  # d back along the gripper's pointing direction
        # Tool points with the cuboid's centre at `meet` after the pick-up; the left's quarter turn
        # about its tool point moves the centre by (0, -h, h), the right's by (0, -h, -h).
        r1, l1 = meet + vec(e, 0, h), meet + vec(-e, 0, h)
        r2, l3 = meet + vec(e, -2 * h, h), meet + vec(-e, -2 * h, h)
        pick, place = start + vec(e, 0, h), goal + vec(-e, 0, h + 0.003)
        clear_r = lambda p: p + vec(0.06, 0, 0.06)
        (pl, rl), (pr, rr) = self.start_pose
        scale = self._scale(speed * 0.85)
        right = Plan(
            times=scale([0, 60, 90, 110, 150, 190, 205, 235, 285, 310, 330, 375, 425, 485, 500, 530, 660]),
            pos=jnp.stack([pr, pick + up(0.08), pick, pick, r1, r1, r1, clear_r(r1), back(r2, r90, 0.06), r2, r2, r2,
                           r2, r2, r2, clear_r(r2), clear_r(r2)]),
            rot=jnp.stack([rr, r0, r0, r0, r0, r0, r0, r0, r90, r90, r90, r90, r0, r0, r0, r0, r0]),
            grip=jnp.array([0, 1, 1, 0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1], jnp.float32),
        )
        left = Plan(
            times=scale([0, 150, 170, 190, 235, 285, 330, 345, 375, 425, 445, 465, 485, 530, 575, 605, 620, 650, 660]),
            pos=jnp.stack([pl, l1 + up(0.07), l1, l1, l1, l1, l1, l1, back(l1, l90, 0.07), l3 + up(0.10),
                           l3 + up(0.07), l3, l3, l3, place + up(0.08), place, place, place + up(0.09),
                           place + up(0.09)]),
            rot=jnp.stack([rl, l0, l0, l0, l0, l90, l90, l90, l90, l0, l0, l0, l0, l0, l0, l0, l0, l0, l0]),
            grip=jnp.array([0, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1], jnp.float32),
        )
        phase_times = scale([0, 90, 110, 150, 235, 285, 375, 425, 530, 605, 620])
        return (left, right), phase_times
