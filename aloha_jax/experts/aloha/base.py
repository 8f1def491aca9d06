"""What the scripted ALOHA experts share: end-effector waypoints -> joint targets by IK,
executed in joint space.

As ACT's scripted policies, each episode is a fixed plan of timed tool-point waypoints (position,
orientation, gripper command) built from the initial object pose; between waypoints the pose is
interpolated (linear position, geodesic rotation, linear gripper). Where ACT drives mocap
bodies welded to the grippers and records the joints, we solve the arm's inverse kinematics
(damped least squares on the model's own kinematic chain, warm-started from the previous step)
and send those joint targets to the joint-space task directly, so the demonstration *is* the
joint-space replay; it is kept only if that replay succeeds. Each step carries a phase label.

    expert = TransferCubeExpert(env)        # or any task's expert (aloha_jax.experts.aloha)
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
from aloha_jax.experts.aloha.kinematics import ArmKinematics
from envs.aloha.constants import START_ARM_POSE


def frame(x, y):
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
