"""Videos of episodes: a trajectory of env states drawn frame by frame, and the same episode under
several decoders side by side (e.g. vanilla closed loop beside BID under action noise).

Each env draws its own states (`Env.draw_states`): Push-T from its JAX rasteriser, ALOHA
through `mujoco.Renderer` (OpenGL: MUJOCO_GL=egl on a GPU machine, osmesa on a CPU one)."""

from __future__ import annotations

import os

import numpy as np

from aloha_jax.utils import video


def frames(env, states: np.ndarray, size: int = 256, initial_state=None, camera: str | None = None) -> list:
    """states [T, S] (the env's `state_vector`s) -> T uint8 frames, as the env draws them
    (`Env.draw_states`: Push-T [size, size, 3] from its rasteriser, ALOHA [size, 4/3 size, 3]
    from `camera`, default its `draw_camera`); `initial_state` (ALOHA, optional) places the
    mocap bodies (e.g. a goal region) as the episode had them."""
    return env.draw_states(states, size, initial_state, camera)


def pick_episode(first: dict, last: dict) -> int:
    """The episode to show from two decoders' recorded outcomes: the first that `last` solves and
    `first` does not, else the first where they differ, else 0."""
    a, b = first["success"] > 0.5, last["success"] > 0.5
    for mask in (b & ~a, a != b):
        if mask.any():
            return int(np.argmax(mask))
    return 0


def outcome_caption(name: str, result: dict, episode: int) -> str:
    """e.g. 'bid: solved at step 143' / 'closed_loop: not solved in 300 steps'."""
    steps = int(result["state"].shape[1])
    if result["success"][episode] > 0.5:
        return f"{name}: solved at step {int(result['steps_to_success'][episode])}"
    return f"{name}: not solved in {steps} steps"


def compare(env, results: dict, workdir: str, tag: str, size: int = 256) -> dict:
    """results {decoder name: recorded per-episode arrays of the same episodes ("success",
    "steps_to_success" [E], "state" [E, T, S])} -> one episode (`pick_episode` of the first and
    last decoder) written as workdir/<name>_<tag>.mp4 per decoder and
    workdir/side_by_side_<tag>.mp4 -> {"episode", "files", "captions"}."""
    names = list(results)
    e = pick_episode(results[names[0]], results[names[-1]])
    # A solved Push-T episode stands still from then on: show until the last decoder's end, plus a second.
    fps = 1.0 / env.dt
    end = min(results[names[0]]["state"].shape[1],
              max(int(r["steps_to_success"][e]) for r in results.values()) + int(round(fps)))
    shown = [frames(env, results[n]["state"][e, :end], size) for n in names]
    captions = [outcome_caption(n, results[n], e) for n in names]
    files = [os.path.join(workdir, f"{n}_{tag}.mp4") for n in names] + [os.path.join(workdir, f"side_by_side_{tag}.mp4")]
    for f, column, caption in zip(files, shown, captions):
        video.write_mp4(f, video.side_by_side([column], [caption]), fps)
    video.write_mp4(files[-1], video.side_by_side(shown, captions), fps)
    return {"episode": e, "files": files, "captions": captions}
