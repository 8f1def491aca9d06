"""Why episodes fail in the physics: the commands of NaN episodes against the actuators' ranges.

A NaN episode is one whose physics produced a non-finite state (`envs.base.nan_guard` then keeps
its last finite state, so the recorded state freezes there). `nan_trace` sets what such episodes
commanded beside what the finite ones did: how often a joint target lay outside its actuator's
range (MuJoCo clamps it there, so the target jumps to the range's end) and how fast the joints
moved in the last steps before the end.
"""

from __future__ import annotations

import numpy as np

MEASURES = ("out_of_range_fraction", "out_of_range_fraction_last", "max_excess", "max_speed_last")


def nan_trace(action, state, nan, low, high, joints, dt: float, last: int = 10) -> dict:
    """action [E, T, A] executed commands; state [E, T, S] the recorded states (a NaN episode's
    freezes at its last finite one); nan [E] bool; low, high [A] the command ranges; joints: the
    command indices that are joint targets (checked against the range; e.g. not grippers); dt the
    control step (s); `last` steps before each episode's end -> {"nan": summary, "finite":
    summary, "episodes": per-episode rows}, each summary the episodes' count and the mean of
    MEASURES: the fraction of an episode's steps with a joint target out of range (overall and
    in its last steps), its largest excess (command units) and its largest state speed in its
    last steps (state units / s)."""
    action, state, nan = np.asarray(action), np.asarray(state), np.asarray(nan, bool)
    joints = np.asarray(joints)
    lo, hi = np.asarray(low)[joints], np.asarray(high)[joints]
    excess = np.maximum(action[..., joints] - hi, lo - action[..., joints]).clip(0)  # [E, T, J]
    out = (excess > 0).any(-1)  # [E, T]
    frozen = np.all(state[:, 1:] == state[:, :-1], axis=-1)  # [E, T - 1]
    speed = np.abs(np.diff(state, axis=1)).max(-1) / dt  # [E, T - 1]
    steps = action.shape[1]
    rows = []
    for e in range(action.shape[0]):
        f = np.flatnonzero(frozen[e])
        n = int(f[0]) + 1 if nan[e] and len(f) else steps  # steps up to the last finite state
        tail = slice(max(0, n - last), n)
        rows.append({"episode": e, "nan": bool(nan[e]), "steps": n,
                     "out_of_range_fraction": float(out[e, :n].mean()),
                     "out_of_range_fraction_last": float(out[e, tail].mean()),
                     "max_excess": float(excess[e, :n].max()),
                     "max_speed_last": float(speed[e, max(0, n - 1 - last):max(1, n - 1)].max())})

    def summary(keep):
        rs = [r for r in rows if keep(r)]
        return {"episodes": len(rs), **{k: (float(np.mean([r[k] for r in rs])) if rs else None) for k in MEASURES}}

    return {"nan": summary(lambda r: r["nan"]), "finite": summary(lambda r: not r["nan"]), "episodes": rows}
