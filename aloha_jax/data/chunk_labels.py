"""Chunk-size labels for adaptive action chunking (Wen et al. 2026), computed from demonstrations.

The heuristic (documented in WORKSPACE.md): a step is *precise* when the demonstration is doing
something that needs feedback soon — its expert phase is one of the task's contact phases
(grasp, insert, place, release, ...), a gripper command changes within `gripper_window` steps,
the task is nearly done (reward >= `precise_reward`: Push-T's final alignment, where the
expert's phases are absent), or, when switched on, the commanded motion is slow (speed below
`slow_fraction` x the episode's median) or turns sharply (more than `turn_degrees`). The label of step t is then
the longest chunk K of `sizes` that ends before the next precise step:

    d(t) = steps from t to the next precise step at or after t (episode end: never precise)
    K_t  = max {K in sizes : K <= d(t)}, or min(sizes) when d(t) < min(sizes)

so chunks are long in free motion, shrink as a contact approaches and stay short through it.
Labels are class indices into `sizes` ([N] int32), computed in memory when a policy with a
chunk-size head trains (the heuristic's config travels in the run's config);
`experiments.label_chunks` writes them, with their distribution per phase, where it is told.
"""

from __future__ import annotations

import ml_collections
import numpy as np

DEFAULT_SIZES = (5, 10, 15, 20, 25, 30)
# Expert phases that involve contact or placement precision, by phase name (any task).
PRECISE_PHASES = ("grasp", "handover", "insert", "place", "release")


def default_config(env_name: str = "") -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.sizes = DEFAULT_SIZES
    c.precise_phases = PRECISE_PHASES
    # ALOHA: the gripper commands are action entries 6 and 13; Push-T has none.
    c.gripper_dims = (6, 13) if env_name.startswith("aloha") else ()
    c.gripper_tol = 0.05  # a command change larger than this (normalised 0..1) is an event
    c.gripper_window = 5  # steps either side of a gripper event that count as precise
    # Push-T has no phases or gripper: its precise part is the final alignment (coverage >= 0.8;
    # 31% of the expert's steps). Speed and turning signals label ~80% of its stop-and-go
    # strokes as precise, so they are off by default.
    c.precise_reward = 0.8 if env_name == "pusht" else 0.0  # 0: off
    c.slow_fraction = 0.0  # 0: off
    c.turn_degrees = 0.0  # 0: off
    return c


def check_sizes(sizes) -> tuple[int, ...]:
    """The chunk sizes as a tuple; raises unless they are distinct, positive and increasing."""
    sizes = tuple(int(s) for s in sizes)
    if not sizes or any(s < 1 for s in sizes) or list(sizes) != sorted(set(sizes)):
        raise ValueError(f"chunk sizes must be distinct positive integers in increasing order, got {sizes}")
    return sizes


def precise_mask(action: np.ndarray, episode_ends: np.ndarray, config, phase: np.ndarray | None = None,
                 phase_names=(), reward: np.ndarray | None = None) -> np.ndarray:
    """action [N, A], episode_ends [E], phase [N] (index into phase_names), reward [N] ->
    precise [N] bool."""
    n = len(action)
    precise = np.zeros(n, bool)
    if config.precise_reward > 0 and reward is not None:
        precise |= np.asarray(reward) >= config.precise_reward
    if phase is not None and len(phase_names):
        ids = [i for i, name in enumerate(phase_names) if name in tuple(config.precise_phases)]
        precise |= np.isin(phase, ids)
    starts = np.concatenate([[0], episode_ends[:-1]]).astype(int)
    for s, e in zip(starts, np.asarray(episode_ends, int)):
        a = np.asarray(action[s:e], np.float64)
        if len(a) < 2:
            continue
        if len(config.gripper_dims):
            g = a[:, list(config.gripper_dims)]
            event = np.any(np.abs(np.diff(g, axis=0)) > config.gripper_tol, axis=1)  # between t and t+1
            for t in np.flatnonzero(event):
                lo, hi = max(0, t - config.gripper_window), min(len(a), t + 1 + config.gripper_window + 1)
                precise[s + lo:s + hi] = True
        if config.slow_fraction > 0 or config.turn_degrees > 0:
            disp = np.diff(a, axis=0)  # [T-1, A]: commanded motion from t to t+1
            speed = np.linalg.norm(disp, axis=1)
            if config.slow_fraction > 0:
                slow = speed < config.slow_fraction * max(np.median(speed), 1e-9)
                precise[s:e - 1] |= slow
            if config.turn_degrees > 0 and len(disp) > 1:
                u, v = disp[:-1], disp[1:]
                cos = np.sum(u * v, 1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-9)
                turn = np.degrees(np.arccos(np.clip(cos, -1, 1))) > config.turn_degrees
                precise[s + 1:e - 1] |= turn
    return precise


def labels_from_mask(precise: np.ndarray, episode_ends: np.ndarray, sizes) -> np.ndarray:
    """precise [N] bool -> class index into sizes [N] int32 (the rule in the module docstring)."""
    sizes = np.asarray(sizes)
    out = np.zeros(len(precise), np.int32)
    starts = np.concatenate([[0], episode_ends[:-1]]).astype(int)
    for s, e in zip(starts, np.asarray(episode_ends, int)):
        t = np.arange(e - s)
        events = np.append(np.flatnonzero(precise[s:e]), np.iinfo(np.int32).max)  # sentinel: none ahead
        d = events[np.searchsorted(events, t)] - t  # steps to the first precise step at or after t
        out[s:e] = np.maximum(np.searchsorted(sizes, d, side="right") - 1, 0)
    return out


def compute(arrays: dict, config, phase_names=()) -> np.ndarray:
    """Labels [N] int32 for a loaded demos.npz (`aloha_jax.data.demos.load`)."""
    sizes = check_sizes(config.sizes)
    mask = precise_mask(arrays["action"], arrays["episode_ends"], config, arrays.get("phase"), phase_names,
                        arrays.get("reward"))
    return labels_from_mask(mask, arrays["episode_ends"], sizes)


def distribution(labels: np.ndarray, sizes, phase: np.ndarray | None = None, phase_names=()) -> dict:
    """{phase name (or 'all'): {K: fraction of that phase's steps labelled K}}."""
    sizes = list(sizes)
    groups = {"all": np.ones(len(labels), bool)}
    if phase is not None and len(phase_names):
        groups.update({name: phase == i for i, name in enumerate(phase_names)})
    out = {}
    for name, m in groups.items():
        n = int(m.sum())
        if n:
            counts = np.bincount(labels[m], minlength=len(sizes))
            out[name] = {"steps": n, **{str(k): float(c / n) for k, c in zip(sizes, counts)}}
    return out
