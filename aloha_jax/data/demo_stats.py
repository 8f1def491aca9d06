"""What a set of Push-T demonstrations looks like, measured from its stored states alone (so the
same numbers can be had for any recorded set, a person's included).

    stats = demo_stats.pusht(demos.load(DIR))

Diffusion Policy's Push-T set, for comparison: 206 human demonstrations, 25,650 frames at 10 Hz
(124.5 steps each on average).
"""

from __future__ import annotations

import numpy as np

# gym-pusht's geometry, in the T's body frame (envs/pusht/geometry.py holds the same; data reads
# stored arrays and imports no env): the agent disc's radius, the T's centre of gravity.
AGENT_RADIUS = 15.0
COG = np.array([0.0, 45.0])
HUMAN_SET = {"episodes": 206, "frames": 25650, "length_mean": 25650 / 206}
# The T's outline, counter-clockwise from the bar's bottom-left corner (body frame): its 8 faces.
_OUTLINE = np.array([[-60, 0], [60, 0], [60, 30], [15, 30], [15, 120], [-15, 120], [-15, 30], [-60, 30]],
                    np.float64)
FACES = ("bar_bottom", "bar_right", "bar_top_right", "stem_right", "stem_top", "stem_left", "bar_top_left",
         "bar_left")


def _to_body(state: np.ndarray) -> np.ndarray:
    """state [N, 5] (agent x, y, T x, y, angle) -> the agent's position in the T's frame [N, 2]."""
    rel = state[:, :2] - state[:, 2:4]
    c, s = np.cos(state[:, 4]), np.sin(state[:, 4])
    return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], -1)


def _face_distances(p: np.ndarray) -> np.ndarray:
    """p [N, 2] body-frame points -> [N, 8] distance to each face of the outline."""
    a, b = _OUTLINE, np.roll(_OUTLINE, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("nfd,fd->nf", p[:, None] - a, ab) / np.sum(ab * ab, -1), 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p[:, None] - closest, axis=-1)


def _entropy_bits(counts: np.ndarray) -> float:
    p = counts[counts > 0] / max(counts.sum(), 1)
    return float(-(p * np.log2(p)).sum()) if len(p) else 0.0


def pusht(arrays: dict, pause_px: float = 1.0, contact_px: float = 2.0, orbit_px: float = 80.0) -> dict:
    """Statistics of Push-T demonstrations (`demos.load`'s arrays; episodes concatenated).

    length: steps per episode (mean, std, quartiles). pause_fraction: share of steps in which
    the agent moves less than `pause_px`. path_length_mean: the agent's travel per episode (px).
    pushes_per_episode: contacts begun (the agent's disc within `contact_px` of the T).
    contact_entropy_bits: entropy of the face touched at each contact's start (8 faces, at most
    3 bits): how varied the pushes are. strategy_entropy_bits: of the episodes' strategy labels
    (None for a set without them).
    orbit_direction_entropy_bits: within an episode, of the direction (counter-/clockwise) the
    agent travels round the T's centre of gravity while more than `orbit_px` from it, averaged
    over episodes: going round both sides in one episode raises it.
    """
    state = np.asarray(arrays["state"], np.float64)
    ends = np.asarray(arrays["episode_ends"])
    starts = np.concatenate([[0], ends[:-1]])
    lengths = ends - starts
    faces = np.zeros(len(FACES), np.int64)
    pauses = moves = pushes = 0
    paths, orbit_h = [], []
    for s0, s1 in zip(starts, ends):
        st = state[s0:s1]
        step = np.linalg.norm(np.diff(st[:, :2], axis=0), axis=-1)
        pauses += int(np.sum(step < pause_px))
        moves += len(step)
        paths.append(float(step.sum()))
        body = _to_body(st)
        dist = _face_distances(body)
        touching = dist.min(-1) <= AGENT_RADIUS + contact_px
        onset = np.flatnonzero(touching[1:] & ~touching[:-1]) + 1
        if touching[0]:
            onset = np.concatenate([[0], onset])
        pushes += len(onset)
        np.add.at(faces, dist[onset].argmin(-1), 1)
        rel = body - COG
        phi = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        far = (np.linalg.norm(rel, axis=-1) > orbit_px)[1:] & (np.linalg.norm(rel, axis=-1) > orbit_px)[:-1]
        turn = np.diff(phi)[far & ~touching[1:] & ~touching[:-1]]  # the hand's own travel, not the T's turn
        turn = turn[np.abs(turn) > 1e-3]
        if len(turn):
            orbit_h.append(_entropy_bits(np.array([np.sum(turn > 0), np.sum(turn < 0)])))
    labels = arrays.get("episode_strategy")  # a set recorded elsewhere may have none
    strategies = np.bincount(np.asarray(labels)) if labels is not None else None
    return {
        "episodes": int(len(lengths)), "steps": int(lengths.sum()),
        "length_mean": float(lengths.mean()), "length_std": float(lengths.std()),
        "length_quartiles": [float(q) for q in np.percentile(lengths, [25, 50, 75])],
        "pause_fraction": pauses / max(moves, 1),
        "path_length_mean": float(np.mean(paths)),
        "pushes_per_episode": pushes / len(lengths),
        "contact_entropy_bits": _entropy_bits(faces),
        "contact_faces": dict(zip(FACES, faces.tolist())),
        "strategy_entropy_bits": _entropy_bits(strategies) if strategies is not None else None,
        "orbit_direction_entropy_bits": float(np.mean(orbit_h)) if orbit_h else 0.0,
        "human_set": HUMAN_SET,
    }
