"""Demonstrator variability for the scripted ALOHA experts: how unevenly a demonstrator times a
plan, seeded per episode.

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


LEVELS = {
    "scripted": Demonstrator(),
    "varied": Demonstrator(variation=1.5, segment_speed=0.25, hesitation=0.05, regrasp=0.1),
    "human": Demonstrator(variation=2.0, segment_speed=0.4, hesitation=0.1, regrasp=0.25),
}


def get(level: str | Demonstrator) -> Demonstrator:
    """A Demonstrator by LEVELS name (or itself)."""
    if isinstance(level, Demonstrator):
        return level
    if level not in LEVELS:
        raise ValueError(f"unknown demonstrator {level!r}; valid: {sorted(LEVELS)}")
    return LEVELS[level]
