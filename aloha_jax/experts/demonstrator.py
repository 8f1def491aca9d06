"""Demonstrator variability for the scripted experts, seeded per episode: how unevenly a
demonstrator times a plan (ALOHA, `Demonstrator`), and how a Push-T demonstrator paces, chooses
and corrects its pushes (`PushTDemonstrator`, built on the same segment-speed law).

A scripted plan (aloha.Plan) is a function of nominal time. A `Demonstrator` turns the episode's
control steps into nominal times with a random clock [T + 1]: per segment of `segment_steps`
steps a speed drawn in 1 +- `segment_speed` (0 for a hesitation, with probability `hesitation`),
rescaled so that the plan still ends by the last step; and, with probability `regrasp`, a
re-grasp: just after the gripper has closed (the nominal time `regrasp_at`, the next phase's
start), the clock runs back `regrasp_steps` steps (the fingers open, the arm backs off along its
approach) and forward again. Human teleoperated demos, which the seeds train on, differ from
ACT's scripts in exactly these ways: uneven speed, pauses, repeated grasps.

`variation` scales what the experts already randomise per episode: the whole plan's speed and
the waypoint jitter (see each expert). LEVELS names the settings; "scripted" is the experts'
former behaviour, identical to it step for step.

Push-T's expert is reactive (it re-plans every step) and has no nominal time, so there the
segment law gives a *pace* in [0, 1] per step (`Demonstrator.pace`: the fraction of the way to
the expert's target the demonstrator's hand goes; 0 in a hesitation) and `PushTDemonstrator`
adds the choices a person makes that a greedy planner does not: going round the other side,
pushing a contact that is not the best one (and correcting afterwards), pushing too far near
the goal, backing off after a push, and a hand tremor. PUSHT_LEVELS names its settings.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class Demonstrator:
    variation: float = 1.0  # scales the expert's whole-plan speed range and waypoint jitter
    segment_speed: float = 0.0  # per-segment speed drawn in 1 +- this
    segment_steps: int = 20
    hesitation: float = 0.0  # probability that a segment pauses (speed 0)
    regrasp: float = 0.0  # probability of one re-grasp per episode
    regrasp_steps: int = 40  # how far (nominal steps) a re-grasp backs up

    def __post_init__(self):
        for name in ("variation", "segment_speed", "hesitation", "regrasp"):
            if getattr(self, name) < 0:
                raise ValueError(f"demonstrator {name} must be >= 0, got {getattr(self, name)}")
        if self.segment_speed >= 1 or self.hesitation >= 1 or self.regrasp > 1:
            raise ValueError(f"demonstrator: segment_speed and hesitation must be < 1 and regrasp <= 1, got "
                             f"{self.segment_speed}, {self.hesitation}, {self.regrasp}")
        if self.segment_steps < 1 or self.regrasp_steps < 1:
            raise ValueError("demonstrator segment_steps and regrasp_steps must be >= 1")

    @property
    def uneven(self) -> bool:
        return bool(self.segment_speed or self.hesitation or self.regrasp)

    def clock(self, rng: jax.Array, num_steps: int, regrasp_at: jax.Array) -> jax.Array:
        """[num_steps + 1] float32 nominal time at each control step (the identity when the
        demonstrator is not `uneven`). regrasp_at: nominal time of a re-grasp's turn."""
        steps = jnp.arange(num_steps + 1, dtype=jnp.float32)
        if not self.uneven:
            return steps
        k_speed, k_pause, k_regrasp = jax.random.split(rng, 3)
        n_seg = -(-num_steps // self.segment_steps)
        speed = 1.0 + self.segment_speed * jax.random.uniform(k_speed, (n_seg,), minval=-1.0, maxval=1.0)
        speed = jnp.where(jax.random.bernoulli(k_pause, self.hesitation, (n_seg,)), 0.0, speed)
        regrasp = jax.random.bernoulli(k_regrasp, self.regrasp)
        back = self.regrasp_steps
        # the forward clock reaches the end of the plan by the last step, the re-grasp's 2 x back
        # steps included
        forward_steps = num_steps - jnp.where(regrasp, 2 * back, 0)
        inc = jnp.repeat(speed, self.segment_steps)[:num_steps]
        inc = inc * num_steps / jnp.maximum(jnp.sum(jnp.where(jnp.arange(num_steps) < forward_steps, inc, 0.0)), 1e-6)
        forward = jnp.concatenate([jnp.zeros(1), jnp.cumsum(inc)])  # [T + 1]
        reached = forward >= regrasp_at
        regrasp &= jnp.any(reached)
        turn = jnp.argmax(reached)  # first step at the re-grasp's nominal time
        t = steps
        rewound = jnp.maximum(jnp.where(t < turn + back, forward[turn] - (t - turn),
                                        forward[turn] - back + (t - turn - back)), 0.0)
        delayed = forward[jnp.clip(t - 2 * back, 0, num_steps).astype(jnp.int32)]
        with_regrasp = jnp.where(t < turn, forward, jnp.where(t < turn + 2 * back, rewound, delayed))
        return jnp.where(regrasp, with_regrasp, forward)


    def pace(self, rng: jax.Array, step: jax.Array) -> jax.Array:
        """The pace [] float32 in [0, 1] at control step `step`: min(1, the speed of the segment
        holding it), drawn as `clock` draws segments (1 +- segment_speed, 0 in a hesitation),
        but from `rng` folded with the segment's index, so a reactive expert that does not know
        its episode's length asks for it step by step. 1 when not `uneven`."""
        if not self.uneven:
            return jnp.ones((), jnp.float32)
        k_speed, k_pause = jax.random.split(jax.random.fold_in(rng, step // self.segment_steps))
        speed = 1.0 + self.segment_speed * jax.random.uniform(k_speed, minval=-1.0, maxval=1.0)
        return jnp.where(jax.random.bernoulli(k_pause, self.hesitation), 0.0, jnp.minimum(speed, 1.0))


@dataclasses.dataclass(frozen=True)
class PushTDemonstrator:
    """How a Push-T demonstrator departs from the greedy expert; every probability is per event.

    pace: segment speeds and hesitations (`Demonstrator.pace`; its other fields are unused here).
    switch: at a new contact choice, the preferred way round the block flips for the episode.
    detour: at a new contact choice, the demonstrator commits to another contact than the
        planner's, a random one of the `detour_top` next best (each at its best push length),
        holding it `hold_steps` steps of contact (or `detour_timeout` steps out of contact); the
        planner corrects afterwards.
    overshoot: at a push started within `near_goal` (keypoint error, px^2) of the goal, the
        push runs `overshoot_scale` times the planned length for `hold_steps` steps.
    backoff: when a push ends, the hand retreats along the face normal for `backoff_steps`
        steps, aiming 2 x `backoff_px` behind the hand, before the next approach.
    tremor: standard deviation (px) of a slowly varying (AR(1), coefficient 0.8) offset added
        to every target but in a hesitation, where the hand rests.
    """

    pace: Demonstrator = Demonstrator()
    switch: float = 0.0
    detour: float = 0.0
    detour_top: int = 6
    detour_timeout: int = 40
    hold_steps: int = 4
    overshoot: float = 0.0
    overshoot_scale: float = 2.5
    near_goal: float = 400.0
    backoff: float = 0.0
    backoff_steps: int = 3
    backoff_px: float = 8.0
    tremor: float = 0.0

    def __post_init__(self):
        for name in ("switch", "detour", "overshoot", "backoff"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"Push-T demonstrator {name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("detour_top", "detour_timeout", "hold_steps", "backoff_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"Push-T demonstrator {name} must be >= 1, got {getattr(self, name)}")
        for name in ("overshoot_scale", "near_goal", "backoff_px", "tremor"):
            if getattr(self, name) < 0:
                raise ValueError(f"Push-T demonstrator {name} must be >= 0, got {getattr(self, name)}")

    @property
    def scripted(self) -> bool:
        """True when this is the greedy expert itself (no draw changes any action)."""
        return not (self.pace.uneven or self.switch or self.detour or self.overshoot or self.backoff or self.tremor)


LEVELS = {
    "scripted": Demonstrator(),
    "varied": Demonstrator(variation=1.5, segment_speed=0.25, hesitation=0.05, regrasp=0.1),
    "human": Demonstrator(variation=2.0, segment_speed=0.4, hesitation=0.1, regrasp=0.25),
}


# Push-T at 10 Hz: a segment is one second. "human" aims at what Diffusion Policy's 206 human
# demonstrations show (pauses, two-sided approaches, corrective re-pushes, overshoot near the
# goal); the levels' statistics are in generate_demos' meta.json and results/bid_table2_human/.
PUSHT_LEVELS = {
    "scripted": PushTDemonstrator(),
    "varied": PushTDemonstrator(pace=Demonstrator(segment_speed=0.3, segment_steps=10, hesitation=0.05),
                                switch=0.05, detour=0.05, overshoot=0.15, backoff=0.2, tremor=1.5),
    "human": PushTDemonstrator(pace=Demonstrator(segment_speed=0.5, segment_steps=10, hesitation=0.1),
                               switch=0.1, detour=0.12, overshoot=0.3, backoff=0.4, tremor=3.0),
}


def get(level: str | Demonstrator) -> Demonstrator:
    """A Demonstrator by LEVELS name (or itself)."""
    if isinstance(level, Demonstrator):
        return level
    if level not in LEVELS:
        raise ValueError(f"unknown demonstrator {level!r}; valid: {sorted(LEVELS)}")
    return LEVELS[level]


def get_pusht(level: str | PushTDemonstrator) -> PushTDemonstrator:
    """A PushTDemonstrator by PUSHT_LEVELS name (or itself)."""
    if isinstance(level, PushTDemonstrator):
        return level
    if level not in PUSHT_LEVELS:
        raise ValueError(f"unknown Push-T demonstrator {level!r}; valid: {sorted(PUSHT_LEVELS)}")
    return PUSHT_LEVELS[level]
