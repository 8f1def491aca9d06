"""Scripted ALOHA experts: end-effector waypoints -> joint targets by IK, executed in joint space.

As ACT's scripted policies, each episode is a fixed plan of timed tool-point waypoints (position,
orientation, gripper command) built from the initial object pose; between waypoints the pose is
interpolated (linear position, geodesic rotation, linear gripper). Where ACT drives mocap
bodies welded to the grippers and records the joints, we solve the arm's inverse kinematics
(damped least squares on the model's own kinematic chain, warm-started from the previous step)
and send those joint targets to the joint-space task directly, so the demonstration *is* the
joint-space replay; it is kept only if that replay succeeds. Each step carries a phase label.

    expert = TransferCubeExpert(env)            # or InsertionExpert
    es = expert.init(rng)
    action, es = expert.act(es, state)      # action [14]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.scipy.spatial.transform import Rotation

from aloha_jax.experts import demonstrator as demonstrators
from aloha_jax.experts.aloha_kinematics import ArmKinematics
from envs.aloha.base import START_ARM_POSE


def _frame(x, y):
    """Rotation whose columns are x, y and x cross y."""
    x, y = jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32)
    return jnp.stack([x, y, jnp.cross(x, y)], axis=1)


@struct.dataclass
class Plan:
    times: jax.Array  # [W] control steps, increasing
    pos: jax.Array  # [W, 3] tool-point positions
    rot: jax.Array  # [W, 3, 3] gripper orientations
    grip: jax.Array  # [W] gripper commands, 0 closed .. 1 open


def interpolate(plan: Plan, t: jax.Array):
    """Tool pose and gripper command at step t (held after the last waypoint)."""
    i = jnp.clip(jnp.searchsorted(plan.times, t, side="right") - 1, 0, plan.times.shape[0] - 2)
    t0, t1 = plan.times[i], plan.times[i + 1]
    a = jnp.clip((t - t0) / jnp.maximum(t1 - t0, 1e-6), 0.0, 1.0)
    pos = plan.pos[i] + a * (plan.pos[i + 1] - plan.pos[i])
    start = Rotation.from_matrix(plan.rot[i])
    turn = (start.inv() * Rotation.from_matrix(plan.rot[i + 1])).as_rotvec()  # geodesic, in the start's frame
    rot = (start * Rotation.from_rotvec(a * turn)).as_matrix()
    grip = plan.grip[i] + a * (plan.grip[i + 1] - plan.grip[i])
    return pos, rot, grip


@struct.dataclass
class ExpertState:
    t: jax.Array  # int32 control step
    q: jax.Array  # [2, 6] last joint targets (IK warm start)
    phase_times: jax.Array  # [len(PHASES)] first step of each phase
    strategy: jax.Array  # int32 (one strategy for transfer cube)
    rng: jax.Array


C60, S60 = float(np.cos(np.pi / 3)), float(np.sin(np.pi / 3))


class ScriptedAlohaExpert:
    """Base: subclasses define STRATEGIES, PHASES, REGRASP_PHASE and `_plans(object_qpos, rng)` ->
    ((left Plan, right Plan), first step of each phase [len(PHASES)]). `demonstrator` (a
    demonstrator.LEVELS name or a Demonstrator) sets how unevenly the plan is executed: the
    plan is followed at the nominal times of its random clock."""

    STRATEGIES: tuple[str, ...] = ()
    PHASES: tuple[str, ...] = ()
    REGRASP_PHASE: str = ""  # the phase whose start follows the grasp: where a re-grasp turns back
    PLAN_STEPS = 400  # the plans' length (ACT's episode), over which the clock is drawn
    ik_rot_weight = 0.3  # orientation vs position in the IK residual (metres per radian)
    # [6] per joint, pulling the IK towards START_ARM_POSE (None: off). Without it the IK reaches
    # steep grasp pitches by rolling the forearm and the wrist half a turn each (roll +-3.14,
    # pitch -p, rotate -+3.14: both at their joint limits) instead of pitching the wrist (0, +p,
    # 0), the same orientation; measured in the demos of all three tasks. Policies trained on
    # the transport demos commanded targets past those limits and, near contact, whipped the
    # light wrist joints until the physics diverged (results/adaptive_transport_place/).
    ik_posture_weight = (0.0, 0.0, 0.0, 0.02, 0.0, 0.02)

    def __init__(self, env, variation: float = 1.0, ik_iters: int = 5,
                 demonstrator: str | demonstrators.Demonstrator = "scripted"):
        self.env = env.unwrapped
        self.kin = (ArmKinematics(self.env.mj_model, "left"), ArmKinematics(self.env.mj_model, "right"))
        self.demonstrator = demonstrators.get(demonstrator)
        self.variation = float(variation) * self.demonstrator.variation
        self.ik_iters = ik_iters
        self.q_start = jnp.asarray(START_ARM_POSE.reshape(2, 8)[:, :6])
        self.start_pose = [k.fk(self.q_start[i]) for i, k in enumerate(self.kin)]

    @staticmethod
    def strategy(es: ExpertState):
        return es.strategy

    def phase(self, es: ExpertState) -> jax.Array:
        """The phase of the plan at the nominal time the last action was planned for."""
        return jnp.sum(self._clock(es.rng, es.phase_times)[es.t] >= es.phase_times) - 1

    def _clock(self, rng, phase_times):
        """[PLAN_STEPS + 1] nominal plan time per control step (demonstrator.Demonstrator.clock)."""
        turn = phase_times[self.PHASES.index(self.REGRASP_PHASE)] if self.REGRASP_PHASE else jnp.inf
        return self.demonstrator.clock(jax.random.fold_in(rng, 1), self.PLAN_STEPS, turn)

    def _plans(self, object_qpos, rng):
        raise NotImplementedError

    def _scale(self, speed):
        return lambda ts: jnp.minimum(jnp.asarray(ts, jnp.float32) * speed, self.PLAN_STEPS - 1.0).at[0].set(0.0)

    def init(self, rng: jax.Array, state=None) -> ExpertState:
        del state
        return ExpertState(t=jnp.zeros((), jnp.int32), q=self.q_start,
                           phase_times=jnp.zeros(len(self.PHASES)), strategy=jnp.zeros((), jnp.int32), rng=rng)

    def act(self, es: ExpertState, state) -> tuple[jax.Array, ExpertState]:
        # The plan is a function of the episode's initial object poses and the expert's key only.
        plans, phase_times = self._plans(state.info["init_state"], es.rng)
        t = self._clock(es.rng, phase_times)[es.t + 1]  # the target for the end of this control step
        actions, qs = [], []
        for side in range(2):
            pos, rot, grip = interpolate(plans[side], t)
            q = self.kin[side].ik(es.q[side], pos, rot, iters=self.ik_iters, rot_weight=self.ik_rot_weight,
                                  posture=self.q_start[side], posture_weight=self.ik_posture_weight)
            qs.append(q)
            actions.append(jnp.concatenate([q, grip[None]]))
        new = es.replace(t=es.t + 1, q=jnp.stack(qs), phase_times=phase_times)
        return jnp.concatenate(actions), new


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
        r_pick = _frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])  # pointing down at 60 deg towards -x
        r_meet = _frame([1.0, 0.0, 0.0], [0.0, 0.0, 1.0])  # pointing +x, fingers close vertically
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
        r_right = _frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])
        r_left = _frame([C60, 0.0, -S60], [0.0, 1.0, 0.0])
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
        r_right = _frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])
        r_left = _frame([C60, 0.0, -S60], [0.0, 1.0, 0.0])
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
        r0 = _frame([-C60, 0.0, -S60], [0.0, -1.0, 0.0])  # right: pointing -x, 60 degrees down
        l0 = _frame([C60, 0.0, -S60], [0.0, 1.0, 0.0])  # left: pointing +x, 60 degrees down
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
