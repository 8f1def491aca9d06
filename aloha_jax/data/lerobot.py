"""Demonstrations to and from the LeRobotDataset format (codebase v3.0), as `lerobot`'s
`LeRobotDataset` reads it:

    meta/info.json                 codebase_version, fps, features {name: {dtype, shape, names}}
    meta/stats.json                per feature min / max / mean / std / count / q01..q99
    meta/tasks.parquet             the task string (pandas index "task") -> task_index
    meta/episodes/chunk-000/file-000.parquet   a row per episode: length, frame range, video times
    data/chunk-000/file-000.parquet            a row per frame
    videos/<key>/chunk-000/file-000.mp4        a camera's frames, episodes back to back (H.264)

Our arrays map to LeRobot's names: a flat observation (or `agent_pos`) -> observation.state, an
image observation (`pixels`) -> observation.image (`pixels.<camera>` -> observation.images.<camera>)
as a video, other observation keys -> observation.<key>, action -> action, reward -> next.reward,
success -> next.success, the last frame of an episode -> next.done. What LeRobot has no name for
(the env state to re-render, the expert's strategy and phase, the episode seeds and initial
states, our meta.json) travels in columns and a file LeRobot ignores (`aloha_jax.*` frame
columns, `aloha_jax/*` episode columns, meta/aloha_jax.json), so a dataset written here reads back
into our format unchanged (images: up to the video codec's loss).
"""

from __future__ import annotations

import glob
import os

import numpy as np

from aloha_jax.utils import io, video

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
OURS = "meta/aloha_jax.json"
_EXTRA = {"state": "aloha_jax.state", "strategy": "aloha_jax.strategy", "phase": "aloha_jax.phase"}
_EPISODE_EXTRA = ("episode_seed", "initial_state", "episode_strategy")
_QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


def _obs_name(key: str, image: bool = False) -> str:
    """Our obs key ("obs", "obs.agent_pos", "obs.pixels", "obs.pixels.top", ...) -> LeRobot's;
    `image`: the key holds camera frames (another camera key, e.g. ALOHA's obs.top, is
    observation.images.top, as LeRobot names gym-aloha's cameras)."""
    sub = key[len("obs."):] if key.startswith("obs.") else ""
    if key == "obs" or sub == "agent_pos":
        return "observation.state"
    if sub == "pixels":
        return "observation.image"
    if sub.startswith("pixels."):
        return "observation.images." + sub[len("pixels."):]
    return ("observation.images." if image else "observation.") + sub


def _is_video(a: np.ndarray) -> bool:
    return a.dtype == np.uint8 and a.ndim == 4 and a.shape[-1] == 3


def frame_columns(arrays: dict) -> dict:
    """Our per-step arrays [N, ...] -> {LeRobot name: (array [N, ...], our key)}, videos included."""
    cols = {}
    for key, a in arrays.items():
        if key == "obs" or key.startswith("obs."):
            cols[_obs_name(key, _is_video(a))] = (a, key)
    cols["action"] = (arrays["action"], "action")
    cols["next.reward"] = (arrays["reward"], "reward")
    cols["next.success"] = (arrays["success"] > 0.5, "success")
    for key, name in _EXTRA.items():
        if key in arrays:
            cols[name] = (arrays[key], key)
    return cols


def _feature(a: np.ndarray, video_info: dict | None = None) -> dict:
    if video_info is not None:
        h, w, c = a.shape[1:]
        return {"dtype": "video", "shape": [h, w, c], "names": ["height", "width", "channels"], "info": video_info}
    shape = list(a.shape[1:]) or [1]
    return {"dtype": str(a.dtype), "shape": shape, "names": None}


def _stats(a: np.ndarray, image: bool) -> dict:
    """LeRobot's per-feature statistics: images per channel [3, 1, 1] in [0, 1]."""
    x = a.astype(np.float64)
    if image:
        x = x.reshape(-1, a.shape[-1]) / 255.0
        shape = lambda v: v.reshape(-1, 1, 1)
    else:
        x = x.reshape(len(a), -1)
        shape = lambda v: v
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0)}
    out.update({k: np.quantile(x, q, axis=0) for k, q in _QUANTILES.items()})
    out = {k: shape(v).tolist() for k, v in out.items()}
    out["count"] = [int(len(a))]
    return out


def _arrow_column(a: np.ndarray):
    """[N] -> a plain column; [N, D] -> fixed_size_list<D>, as LeRobot writes them."""
    import pyarrow as pa

    if a.ndim == 1:
        return pa.array(a)
    flat = a.reshape(len(a), -1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])


def export(demos_dir: str, out: str, fps: float, task: str, robot_type: str | None = None) -> dict:
    """Writes the demos in `demos_dir` (our format, `data.demos`) as a LeRobotDataset in `out`
    (which must not hold one already) -> its info.json. fps: control steps per second."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from aloha_jax.data import demos

    arrays, meta = demos.load(demos_dir), demos.load_meta(demos_dir)
    if os.path.exists(out) and (not os.path.isdir(out) or os.listdir(out)):
        raise ValueError(f"{out} exists and is not an empty folder; choose a new output folder")
    ends = arrays["episode_ends"].astype(np.int64)
    starts = np.concatenate([[0], ends[:-1]])
    n, e = int(ends[-1]), len(ends)
    step = arrays["step_index"].astype(np.int64)
    cols = frame_columns(arrays)
    vinfo = {"video.fps": fps, "video.codec": "h264", "video.pix_fmt": "yuv420p", "video.is_depth_map": False,
             "has_audio": False}
    videos = {k: a for k, (a, _) in cols.items() if _is_video(a)}
    done = np.zeros(n, bool)
    done[ends - 1] = True
    table = {k: a for k, (a, _) in cols.items() if k not in videos}
    table.update({"next.done": done, "timestamp": (step / fps).astype(np.float32), "frame_index": step,
                  "episode_index": arrays["episode_index"].astype(np.int64), "index": np.arange(n, dtype=np.int64),
                  "task_index": np.zeros(n, np.int64)})
    features = {k: _feature(a) for k, a in table.items()}
    features.update({k: _feature(a, vinfo) for k, a in videos.items()})
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": robot_type, "total_episodes": e, "total_frames": n,
            "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
            "fps": fps, "splits": {"train": f"0:{e}"}, "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if videos else None, "features": features}
    with io.atomic_dir(out) as tmp:
        _write_parquet(pq, pa.table({k: _arrow_column(a) for k, a in table.items()}),
                       os.path.join(tmp, DATA_PATH.format(chunk_index=0, file_index=0)))
        episodes = {"episode_index": np.arange(e, dtype=np.int64), "tasks": [[task]] * e,
                    "length": ends - starts, "data/chunk_index": np.zeros(e, np.int64),
                    "data/file_index": np.zeros(e, np.int64), "dataset_from_index": starts, "dataset_to_index": ends}
        for key, frames in videos.items():
            video.write_mp4(os.path.join(tmp, VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)), frames,
                            fps, extra=["-g", "2"])
            episodes.update({f"videos/{key}/chunk_index": np.zeros(e, np.int64),
                             f"videos/{key}/file_index": np.zeros(e, np.int64),
                             f"videos/{key}/from_timestamp": starts / fps, f"videos/{key}/to_timestamp": ends / fps})
        for key in _EPISODE_EXTRA:
            episodes[f"aloha_jax/{key}"] = arrays[key][:e].astype(np.int64 if key != "initial_state" else np.float64)
        _write_parquet(pq, pa.table({k: v if isinstance(v, list) else _arrow_column(np.asarray(v))
                                     for k, v in episodes.items()}), os.path.join(tmp, EPISODES_PATH))
        _write_tasks(os.path.join(tmp, "meta", "tasks.parquet"), task)
        stats = {k: _stats(a, k in videos) for k, a in {**table, **videos}.items()}
        io.write_json(os.path.join(tmp, "meta", "stats.json"), stats)
        io.write_json(os.path.join(tmp, OURS), {"meta": meta, "step_keys": {k: ours for k, (_, ours) in cols.items()}})
        io.write_json(os.path.join(tmp, "meta", "info.json"), info)
    return info


def _write_parquet(pq, table, path: str) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def _write_tasks(path: str, task: str) -> None:
    """LeRobot reads the task strings from the pandas index named "task"."""
    import pandas as pd

    pd.DataFrame({"task_index": [0]}, index=pd.Index([task], name="task")).to_parquet(path)


def _column(table, name: str) -> np.ndarray:
    """A parquet column (scalar, fixed- or variable-size list) -> numpy [N] or [N, D]."""
    import pyarrow as pa

    col = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        return np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(len(col), -1)
    return col.to_numpy(zero_copy_only=False)


def load(root: str) -> tuple[dict, dict]:
    """A LeRobotDataset folder (v3.0) -> (our per-step and per-episode arrays, our meta.json
    when the dataset was written here, else {}). A ValueError names what is missing or unreadable."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    info = _read_json(os.path.join(root, "meta", "info.json"))
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3"):
        raise ValueError(f"{root}: codebase_version {version!r}; this reads v3.0 (convert older datasets with "
                         "lerobot's convert_dataset_v21_to_v30)")
    fps = float(info["fps"])
    data = pa.concat_tables([pq.read_table(p) for p in _files(root, "data")])
    eps = pa.concat_tables([pq.read_table(p) for p in _files(root, os.path.join("meta", "episodes"))])
    ours = io.read_json(os.path.join(root, OURS)) if os.path.exists(os.path.join(root, OURS)) else {}
    step_keys = ours.get("step_keys", {})
    features = info["features"]
    n = data.num_rows
    arrays = {}
    for name, ft in features.items():
        if ft["dtype"] == "video":
            arrays[step_keys.get(name, _our_obs_key(name))] = _video_frames(root, info, eps, name, fps, n)
        elif name in step_keys:
            arrays[step_keys[name]] = _column(data, name)
        elif name.startswith("observation."):
            arrays[_our_obs_key(name)] = _column(data, name).astype(np.float32)
    if "success" in arrays:
        arrays["success"] = arrays["success"].astype(np.float32)
    ends = np.asarray(_column(eps, "dataset_to_index"), np.int64)
    lengths = np.asarray(_column(eps, "length"), np.int32)
    e = len(ends)
    arrays.setdefault("action", _column(data, "action").astype(np.float32))
    arrays.setdefault("reward", _column(data, "next.reward").astype(np.float32) if "next.reward" in features
                      else np.zeros(n, np.float32))
    arrays.setdefault("success", _column(data, "next.success").astype(np.float32) if "next.success" in features
                      else np.zeros(n, np.float32))
    arrays.setdefault("strategy", np.zeros(n, np.int32))
    arrays["episode_index"] = _column(data, "episode_index").astype(np.int32)
    arrays["step_index"] = _column(data, "frame_index").astype(np.int32)
    arrays.update(episode_ends=ends, episode_length=lengths)
    for key in _EPISODE_EXTRA:
        col = f"aloha_jax/{key}"
        arrays[key] = _column(eps, col) if col in eps.column_names else np.zeros((e,) + ((0,) if key == "initial_state" else ()))
    arrays["episode_seed"] = arrays["episode_seed"].astype(np.uint32)
    arrays["episode_strategy"] = arrays["episode_strategy"].astype(np.int32)
    arrays["initial_state"] = arrays["initial_state"].astype(np.float32).reshape(e, -1)
    return arrays, ours.get("meta", {})


def _our_obs_key(name: str) -> str:
    """LeRobot's observation name -> our obs key (the inverse of `_obs_name` for a foreign dataset)."""
    sub = name[len("observation."):]
    if sub == "state":
        return "obs"
    if sub == "image":
        return "obs.pixels"
    if sub.startswith("images."):
        return "obs.pixels." + sub[len("images."):]
    return "obs." + sub


def _video_frames(root, info, eps, key, fps, n) -> np.ndarray:
    """Every frame of video feature `key` in frame order [N, H, W, 3], from its episodes' files."""
    out, cache = [], {}
    lengths = _column(eps, "length")
    chunks, files = _column(eps, f"videos/{key}/chunk_index"), _column(eps, f"videos/{key}/file_index")
    starts = _column(eps, f"videos/{key}/from_timestamp")
    for i, length in enumerate(lengths):
        path = os.path.join(root, info["video_path"].format(video_key=key, chunk_index=int(chunks[i]),
                                                            file_index=int(files[i])))
        if path not in cache:
            cache[path] = video.read_mp4(path)[0]
        first = int(round(float(starts[i]) * fps))
        out.append(cache[path][first:first + int(length)])
    frames = np.concatenate(out)
    if len(frames) != n:
        raise ValueError(f"{root}: video {key} holds {len(frames)} frames for {n} data rows")
    return frames


def _files(root: str, sub: str) -> list[str]:
    paths = sorted(glob.glob(os.path.join(root, sub, "*", "*.parquet")))
    if not paths:
        raise ValueError(f"{root}: no parquet files under {sub}/ (not a LeRobot v3.0 dataset?)")
    return paths


def _read_json(path: str) -> dict:
    try:
        return io.read_json(path)
    except FileNotFoundError:
        raise ValueError(f"{path} is missing (not a LeRobot dataset?)") from None
