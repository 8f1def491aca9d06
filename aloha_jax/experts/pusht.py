"""A scripted, jittable Push-T expert: greedy quasi-static push planning + collision-free approach.

The T in gym-pusht is frictionless and quasi-static: a disc pushing a face with inward normal n
at point c moves it (per unit of push along n) by

    dp = k n,   dtheta = k (r x n) / I,   k = 1 / (1/m + (r x n)^2 / I),   r = c - cog,

which is the impulse pymunk's solver applies. Every control step the expert scores 36 contact
points on the T's outline x 5 push lengths with this model (integrated in four increments),
by the rate at which each would lower the keypoint error to the goal (gain / time, time
counting the trip around the block to reach that contact), and pushes the best one. Getting
there goes (a) straight to a staging point behind the contact when that path is clear of the
T, else (b) round the block on a circle about its centre of gravity — clockwise or
counter-clockwise, the episode's *strategy*, drawn at random and recorded, so demonstrations
are multimodal (the same state can be solved by going round either side).

A `demonstrator` level (experts.demonstrator.PUSHT_LEVELS: scripted, varied, human) makes the
expert push as a person does: at an uneven pace with hesitations, sometimes round the other
side, sometimes on a contact that is not the best one (then corrected), too far near the goal,
backing off after a push, with a tremor; "scripted" is the greedy expert, step for step.

    expert = PushTExpert(env, demonstrator="human")
    es = expert.init(rng)                      # per episode (vmap for a batch)
    action, es = expert.act(es, env_state)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from aloha_jax.experts import demonstrator as dm
from envs.pusht import geometry

RADIUS = 15.0  # agent disc
MASS = 1.0
INERTIA = 3000.0
STRATEGIES = ("counter_clockwise", "clockwise")  # direction of travel round the block


def _edge(a, b, normal, n):
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.asarray(a, np.float32) * (1 - t) + np.asarray(b, np.float32) * t
    return pts, np.repeat(np.asarray(normal, np.float32)[None], n, 0)


def _candidates():
    """Contact points on the T's outline (body frame) with inward normals, away from corners
    and from the concave corners where the disc would touch two faces."""
    c = RADIUS + 3.0
    edges = [
        _edge((-57, 0), (57, 0), (0, 1), 9),  # bar underside
        _edge((60, 3), (60, 27), (-1, 0), 3),  # bar right end
        _edge((-60, 3), (-60, 27), (1, 0), 3),  # bar left end
        _edge((15 + c, 30), (57, 30), (0, -1), 3),  # bar top, right of the stem
        _edge((-57, 30), (-15 - c, 30), (0, -1), 3),  # bar top, left of the stem
        _edge((15, 30 + c), (15, 117), (-1, 0), 6),  # stem right side
        _edge((-15, 30 + c), (-15, 117), (1, 0), 6),  # stem left side
        _edge((-12, 120), (12, 120), (0, -1), 3),  # stem top
    ]
    pts = np.concatenate([e[0] for e in edges])
    nrm = np.concatenate([e[1] for e in edges])
    return pts, nrm


CAND_POINTS, CAND_NORMALS = _candidates()  # [36, 2] each
PUSH_LENGTHS = np.array([3.0, 8.0, 15.0, 30.0, 50.0], np.float32)
GOAL_KEYPOINTS = np.asarray(geometry.keypoints(jnp.asarray(geometry.GOAL_POSE)))


@struct.dataclass
class ExpertState:
    strategy: jax.Array  # int32: index into STRATEGIES
    target: jax.Array  # int32: committed contact candidate (-1: none)
    direction: jax.Array  # float32 +1 / -1: current orbit direction (flips where a wall blocks it)
    flips: jax.Array  # int32: direction flips since a contact was last reached
    banned: jax.Array  # bool [num_candidates]: contacts found unreachable (both ways blocked)
    rng: jax.Array
    # the demonstrator's (constant under "scripted")
    preferred: jax.Array  # float32 +1 / -1: the way round the block the episode prefers now
    step: jax.Array  # int32 control step
    forced: jax.Array  # int32: contact held against the planner (a detour or an overshoot), -1: none
    forced_length: jax.Array  # float32 px: the held push's length
    forced_left: jax.Array  # int32: steps of contact the hold still lasts
    forced_age: jax.Array  # int32: steps of the hold spent out of contact
    engaged: jax.Array  # bool: in contact at the previous step
    last_normal: jax.Array  # float32 [2]: inward normal of the last contact pushed (world)
    backoff_left: jax.Array  # int32: back-off steps still to go
    tremor: jax.Array  # float32 [2]: the hand's tremor offset (px)


def keypoint_cost(pose: jax.Array) -> jax.Array:
    """Mean squared distance (px^2) of the T's 8 corners to the goal's; pose [..., 3] -> [...]."""
    d = geometry.keypoints(pose) - jnp.asarray(GOAL_KEYPOINTS)
    return jnp.mean(jnp.sum(d * d, -1), -1)


def predict_push(pose: jax.Array, point_b: jax.Array, normal_b: jax.Array, length: jax.Array, n: int = 4):
    """Pose [3] after the disc pushes body point `point_b` [2] along its inward normal by
    `length` px, the push direction following the face as the T turns."""
    cog = jnp.asarray(geometry.COG)

    def inc(pose, _):
        rot = geometry.rotation(pose[2])
        nrm = rot @ normal_b
        r = rot @ (point_b - cog)
        rxn = r[0] * nrm[1] - r[1] * nrm[0]
        k = 1.0 / (1.0 / MASS + rxn * rxn / INERTIA)
        step = length / n
        return pose + step * k * jnp.array([nrm[0] / MASS, nrm[1] / MASS, rxn / INERTIA]), None

    pose, _ = jax.lax.scan(inc, pose, None, length=n)
    return pose


def _box_distance(local: jax.Array) -> jax.Array:
    """local: [..., 2] body-frame points -> [...] distance to the T (0 inside)."""
    b = jnp.asarray(geometry.RECT_BOUNDS)
    x, y = local[..., None, 0], local[..., None, 1]
    dx = jnp.maximum(jnp.maximum(b[:, 0] - x, x - b[:, 1]), 0.0)
    dy = jnp.maximum(jnp.maximum(b[:, 2] - y, y - b[:, 3]), 0.0)
    return jnp.min(jnp.sqrt(dx * dx + dy * dy), -1)


def _to_body(pose, pts):
    return (pts - pose[:2]) @ geometry.rotation(pose[2])


def _segment_clear(pose, a, b, margin):
    t = jnp.linspace(0.0, 1.0, 12)[:, None]
    pts = a * (1 - t) + b * t
    return jnp.all(_box_distance(_to_body(pose, pts)) >= RADIUS + margin)


class PushTExpert:
    """Batched by `jax.vmap` over (expert_state, env_state); all methods are pure."""

    staging = 30.0  # px behind the contact from which the final approach runs along the normal
    lookahead = 50.0  # px: how far ahead on the path the PD target is put (sets travel speed)
    orbit_margin = 10.0

    def __init__(self, env, demonstrator: str | dm.PushTDemonstrator = "scripted"):
        self.env = env.unwrapped
        self.demo = dm.get_pusht(demonstrator)
        if self.demo.detour_top >= len(CAND_POINTS):
            raise ValueError(f"Push-T demonstrator detour_top must be < {len(CAND_POINTS)} (the contacts but the "
                             f"planner's), got {self.demo.detour_top}")

    def init(self, rng: jax.Array, strategy: jax.Array | None = None) -> ExpertState:
        rng, k = jax.random.split(rng)
        if strategy is None:
            strategy = jax.random.randint(k, (), 0, len(STRATEGIES))
        strategy = jnp.asarray(strategy, jnp.int32)
        i32, f32 = (lambda v: jnp.asarray(v, jnp.int32)), (lambda v: jnp.asarray(v, jnp.float32))
        return ExpertState(strategy=strategy, target=i32(-1), direction=self._preferred(strategy), flips=i32(0),
                           banned=jnp.zeros(len(CAND_POINTS), bool), rng=rng, preferred=self._preferred(strategy),
                           step=i32(0), forced=i32(-1), forced_length=f32(0.0), forced_left=i32(0),
                           forced_age=i32(0), engaged=jnp.asarray(False), last_normal=jnp.zeros(2, jnp.float32),
                           backoff_left=i32(0), tremor=jnp.zeros(2, jnp.float32))

    @staticmethod
    def _preferred(strategy):
        return jnp.where(strategy == 0, 1.0, -1.0)

    STRATEGIES = STRATEGIES

    @staticmethod
    def strategy(es: ExpertState) -> jax.Array:
        return es.strategy

    def _plan(self, pose, agent, committed, banned):
        """Scores every (contact, push length). Returns (rate [C, L], -inf where invalid; the best
        flat index; any_valid; per contact p_pre, normal, staging point [C, 2] and engaged [C])."""
        rot = geometry.rotation(pose[2])
        pts_w = jnp.asarray(CAND_POINTS) @ rot.T + pose[:2]  # [C, 2]
        nrm_w = jnp.asarray(CAND_NORMALS) @ rot.T
        p_pre = pts_w - nrm_w * (RADIUS + 0.5)  # disc centre touching the contact
        stage = p_pre - nrm_w * self.staging
        c_now = keypoint_cost(pose)

        after = jax.vmap(  # [C, L]
            lambda p, n: jax.vmap(lambda length: predict_push(pose, p, n, length))(jnp.asarray(PUSH_LENGTHS))
        )(jnp.asarray(CAND_POINTS), jnp.asarray(CAND_NORMALS))
        c_after = keypoint_cost(after)
        kps = geometry.keypoints(after)  # the T must stay clear of the walls (at 7 and 504)
        in_walls = jnp.all((kps > 9.0) & (kps < 502.0), axis=(-1, -2))
        reachable = jnp.all((stage > 2.0) & (stage < 510.0), -1)

        dist = jnp.linalg.norm(agent - p_pre, axis=-1)
        engaged = dist < 6.0
        path = jnp.linalg.norm(agent - stage, axis=-1) * 1.6 + self.staging
        travel = jnp.where(engaged, 0.0, 0.5 + path / 250.0)
        travel = jnp.where(jnp.arange(len(CAND_POINTS)) == committed, 0.7 * travel, travel)
        push_time = 0.2 + jnp.asarray(PUSH_LENGTHS) / 150.0
        gain = c_now - c_after
        rate = gain / (travel[:, None] + push_time[None, :])
        valid = (gain > 0) & in_walls & (reachable & ~banned)[:, None]
        rate = jnp.where(valid, rate, -jnp.inf)
        return rate, jnp.argmax(rate.reshape(-1)), jnp.any(valid), p_pre, nrm_w, stage, engaged

    def _choose(self, es: ExpertState, rate, best_i, best_length, engaged, pose, key):
        """The demonstrator's contact and push length: the planner's, or one held against it (a
        detour at a new contact choice; an overshoot at a push begun near the goal). Returns
        (contact, length, es with preference and hold updated)."""
        d = self.demo
        k_switch, k_detour, k_pick, k_over = jax.random.split(key, 4)
        new_choice = (best_i != es.target) & (es.forced < 0)
        flip = new_choice & jax.random.bernoulli(k_switch, d.switch)
        preferred = jnp.where(flip, -es.preferred, es.preferred)
        direction = jnp.where(flip, preferred, es.direction)
        # a detour: another contact than the planner's, one of the `detour_top` next best (each
        # contact scored by its best push length), pushed at that best length
        per_contact = jnp.where(jnp.arange(len(CAND_POINTS)) == best_i, -jnp.inf, jnp.max(rate, -1))
        top_rate, top = jax.lax.top_k(per_contact, d.detour_top)
        pick = top[jax.random.categorical(k_pick, jnp.where(jnp.isfinite(top_rate), 0.0, -jnp.inf))]
        detour = new_choice & jnp.isfinite(top_rate[0]) & jax.random.bernoulli(k_detour, d.detour)
        forced = jnp.where(detour, pick, es.forced)
        forced_length = jnp.where(detour, jnp.asarray(PUSH_LENGTHS)[jnp.argmax(rate[pick])], es.forced_length)
        held = forced >= 0
        fresh = detour | ~held
        i = jnp.where(held, forced, best_i)
        length = jnp.where(held, forced_length, best_length)
        onset = engaged[i] & ~es.engaged & ~held
        over = onset & (keypoint_cost(pose) < d.near_goal) & jax.random.bernoulli(k_over, d.overshoot)
        length = jnp.where(over, length * d.overshoot_scale, length)
        forced = jnp.where(over, i, forced)
        forced_length = jnp.where(over, length, forced_length)
        fresh = fresh | over
        left = jnp.where(fresh, d.hold_steps, es.forced_left) - engaged[i].astype(jnp.int32)
        age = jnp.where(fresh, 0, es.forced_age + (~engaged[i]).astype(jnp.int32))  # steps not in contact
        release = (left <= 0) | (age > d.detour_timeout)
        es = es.replace(preferred=preferred, direction=direction, forced=jnp.where(release, -1, forced),
                        forced_length=forced_length, forced_left=left, forced_age=age)
        return i.astype(jnp.int32), length, es

    def _hand(self, es: ExpertState, target, agent, engaged, nrm, key):
        """Where the demonstrator's hand aims given the expert's target: a back-off after a push
        ends, the segment's pace (0: a hesitation), the tremor. Returns (target, es)."""
        d = self.demo
        k_back, k_tremor = jax.random.split(key)
        ended = es.engaged & ~engaged
        left = jnp.where(ended & jax.random.bernoulli(k_back, d.backoff), d.backoff_steps, es.backoff_left)
        target = jnp.where(left > 0, agent - es.last_normal * 2.0 * d.backoff_px, target)
        pace = d.pace.pace(jax.random.fold_in(es.rng, 1), es.step)
        target = jnp.where(pace < 1.0, agent + pace * (target - agent), target)
        tremor = 0.8 * es.tremor + 0.6 * d.tremor * jax.random.normal(k_tremor, (2,))
        # a hesitating hand rests: no tremor while the pace is 0
        target = jnp.clip(jnp.where(pace > 0.0, target + tremor, target), 0.0, 512.0)
        es = es.replace(backoff_left=jnp.maximum(left - 1, 0), tremor=tremor, engaged=engaged,
                        last_normal=jnp.where(engaged, nrm, es.last_normal))
        return target, es

    def act(self, es: ExpertState, state) -> tuple[jax.Array, ExpertState]:
        """-> (action [2]: target agent position in px, new expert state)."""
        data = state.data
        pose, agent = self.env.block_pose(data), self.env.agent_pos(data)
        rate, flat, any_valid, p_pre_c, nrm_c, stage_c, engaged_c = self._plan(pose, agent, es.target, es.banned)
        i, j = flat // len(PUSH_LENGTHS), flat % len(PUSH_LENGTHS)
        i = jnp.where(any_valid, i, jnp.maximum(es.target, 0))
        length = jnp.asarray(PUSH_LENGTHS)[j]
        scripted = self.demo.scripted  # static: the greedy expert runs none of the demonstrator's draws
        if not scripted:
            k_choose, k_hand = jax.random.split(jax.random.fold_in(es.rng, 2 + es.step))
            i, length, es = self._choose(es, rate, i, length, engaged_c, pose, k_choose)
        p_pre, nrm, stage, engaged = p_pre_c[i], nrm_c[i], stage_c[i], engaged_c[i]

        # (1) Engaged: push along the normal, re-centred on the chosen contact point.
        push_target = p_pre + nrm * length
        # (2) In the corridor behind the contact: slide in along the normal.
        rel = agent - p_pre
        u = rel @ nrm  # negative behind the face
        lateral = jnp.abs(rel @ jnp.array([-nrm[1], nrm[0]]))
        in_corridor = (u > -self.staging - 8.0) & (u < 1.0) & (lateral < 4.0)
        # (3) Straight to the staging point when that path does not touch the T.
        to_stage = stage - agent
        d_stage = jnp.linalg.norm(to_stage)
        direct = agent + to_stage * jnp.minimum(1.0, self.lookahead / jnp.maximum(d_stage, 1e-6))
        clear = _segment_clear(pose, agent, stage, 2.0)
        # (4) Otherwise orbit the centre of gravity in the episode's direction.
        cog = geometry.body_to_world(pose, jnp.asarray(geometry.COG)[None])[0]
        orbit_r = 77.0 + RADIUS + self.orbit_margin
        rad = agent - cog
        r = jnp.linalg.norm(rad)
        phi = jnp.arctan2(rad[1], rad[0])
        def orbit_point(sign):
            ahead = phi + sign * self.lookahead / orbit_r
            return cog + orbit_r * jnp.array([jnp.cos(ahead), jnp.sin(ahead)])

        # The agent cannot leave [0, 512]^2: where the orbit runs out of it (the T is near a
        # wall), the gap is too narrow to pass, so turn round and go the other way.
        sign = es.direction
        blocked = jnp.any(jnp.abs(jnp.clip(orbit_point(sign), 5.0, 507.0) - orbit_point(sign)) > 0)
        sign = jnp.where(blocked, -sign, sign)
        on_orbit = orbit_point(sign)
        radial = rad / jnp.maximum(r, 1e-6)
        tangent = sign * jnp.array([-radial[1], radial[0]])
        outward = agent + 40.0 * radial + 15.0 * tangent
        orbit = jnp.where(r < orbit_r - 8.0, outward, on_orbit)

        target = jnp.where(
            engaged, push_target,
            jnp.where(in_corridor, p_pre, jnp.where(clear, direct, orbit)),
        )
        # Nothing improves (rare: T pinned at a wall): hold still rather than push blindly.
        target = jnp.where(any_valid, target, agent)
        target = jnp.clip(target, 0.0, 512.0)
        # Back to the episode's preferred direction once a contact is reached.
        # Blocked both ways (the T in a corner): give that contact up until one is reached.
        direction = jnp.where(engaged, es.preferred, sign)
        flips = jnp.where(engaged, 0, es.flips + blocked.astype(jnp.int32))
        give_up = flips >= 2
        banned = jnp.where(engaged, False, es.banned | (give_up & (jnp.arange(len(CAND_POINTS)) == i)))
        flips = jnp.where(give_up, 0, flips)
        if not scripted:
            target, es = self._hand(es, target, agent, engaged, nrm, k_hand)
        return target, es.replace(target=i.astype(jnp.int32), direction=direction, flips=flips,
                                  banned=banned, step=es.step + 1)
