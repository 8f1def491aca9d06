"""LeRobotDataset export / import: the files and Arrow types LeRobot's loader reads (checked
with pyarrow as `lerobot.datasets` reads them), an exact round trip of state demos, and images
through MP4 video."""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from aloha_jax.data import demos, lerobot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(module, *flags):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", module, *flags], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_export_has_lerobots_layout_and_types_and_round_trips(pusht_demo_dir, tmp_path):
    out = tmp_path / "lerobot"
    res = _run("experiments.export_lerobot", f"--demos={pusht_demo_dir}", f"--workdir={out}")
    assert res.returncode == 0, res.stderr[-2000:]
    orig = demos.load(pusht_demo_dir)
    n, e = len(orig["action"]), len(orig["episode_ends"])
    info = json.load(open(out / "meta" / "info.json"))
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["total_frames"] == n
    assert info["total_episodes"] == e and info["total_tasks"] == 1 and info["video_path"] is None

    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    types = {f.name: f.type for f in data.schema}
    assert types["observation.state"] == pa.list_(pa.float32(), 5) and types["action"] == pa.list_(pa.float32(), 2)
    assert types["timestamp"] == pa.float32() and types["next.reward"] == pa.float32()
    assert types["next.done"] == pa.bool_() and types["next.success"] == pa.bool_()
    for k in ("frame_index", "episode_index", "index", "task_index"):
        assert types[k] == pa.int64(), k
    assert set(types) == set(info["features"])  # every declared feature is a column, and no other
    for name, ft in info["features"].items():  # declared shapes: [1] scalars, [D] vectors
        assert ft["shape"] == ([types[name].list_size] if pa.types.is_fixed_size_list(types[name]) else [1]), name
    assert data.column("index").to_pylist() == list(range(n))
    ts = data.column("timestamp").to_numpy()
    np.testing.assert_allclose(ts, data.column("frame_index").to_numpy() / 10, atol=1e-6)
    done = data.column("next.done").to_numpy(zero_copy_only=False)
    assert np.flatnonzero(done).tolist() == (orig["episode_ends"] - 1).tolist()

    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pydict()
    assert eps["episode_index"] == list(range(e)) and eps["dataset_to_index"] == orig["episode_ends"].tolist()
    assert eps["length"] == orig["episode_length"].tolist() and eps["tasks"][0] == ["Push the T-shaped block onto the T-shaped target."]
    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")
    assert tasks.index.name == "task" and tasks.iloc[0].name.startswith("Push the T") and tasks["task_index"].tolist() == [0]
    stats = json.load(open(out / "meta" / "stats.json"))
    s = stats["observation.state"]
    assert set(s) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"} and s["count"] == [n]
    np.testing.assert_allclose(s["mean"], orig["obs"].mean(0), rtol=1e-5)

    back = tmp_path / "demos_back"
    res = _run("experiments.import_lerobot", f"--root={out}", f"--workdir={back}")
    assert res.returncode == 0, res.stderr[-2000:]
    again = demos.load(str(back))
    assert sorted(again) == sorted(orig)
    for k, v in orig.items():
        assert again[k].dtype == v.dtype, k
        np.testing.assert_array_equal(again[k], v, err_msg=k)
    assert demos.load_meta(str(back))["env"] == "pusht"

    res = _run("experiments.export_lerobot", f"--demos={pusht_demo_dir}", f"--workdir={out}")
    assert res.returncode == 2 and "is not an empty folder" in res.stderr  # nothing overwritten


def _pixel_demos(folder, episodes=(5, 7), key="obs.pixels"):
    """Small pixel demos: moving gradients, so frames differ and the codec has something to keep."""
    n = sum(episodes)
    t = np.arange(n)
    pixels = np.arange(32)[None, :, None, None] * 3 + t[:, None, None, None] * 12 + np.arange(3) * 40
    pixels = np.broadcast_to(np.clip(pixels, 0, 255), (n, 32, 32, 3)).astype(np.uint8)
    ends = np.cumsum(episodes)
    index = np.repeat(np.arange(len(episodes)), episodes)
    arrays = {key: pixels, "obs.agent_pos": np.random.default_rng(0).uniform(0, 512, (n, 2)).astype(np.float32),
              "state": np.zeros((n, 5), np.float32), "action": np.ones((n, 2), np.float32),
              "reward": np.linspace(0, 1, n).astype(np.float32), "success": (t == ends[index] - 1).astype(np.float32),
              "strategy": np.zeros(n, np.int32), "episode_index": index.astype(np.int32),
              "step_index": (t - np.r_[0, ends[:-1]][index]).astype(np.int32), "episode_ends": ends,
              "episode_seed": np.array([11, 12], np.uint32), "initial_state": np.zeros((2, 5), np.float32),
              "episode_strategy": np.zeros(2, np.int32), "episode_length": np.array(episodes, np.int32)}
    demos.write(str(folder), arrays, {"env": "pusht"}, {"env": "pusht"})
    return arrays


def test_images_travel_as_mp4_video(tmp_path):
    arrays = _pixel_demos(tmp_path / "demos")
    info = lerobot.export(str(tmp_path / "demos"), str(tmp_path / "lr"), fps=10, task="t")
    ft = info["features"]["observation.image"]
    assert ft["dtype"] == "video" and ft["shape"] == [32, 32, 3] and ft["names"] == ["height", "width", "channels"]
    assert "observation.image" not in pq.read_table(tmp_path / "lr" / "data" / "chunk-000" / "file-000.parquet").column_names
    assert (tmp_path / "lr" / "videos" / "observation.image" / "chunk-000" / "file-000.mp4").exists()
    eps = pq.read_table(tmp_path / "lr" / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pydict()
    assert eps["videos/observation.image/from_timestamp"] == [0.0, 0.5]
    img = json.load(open(tmp_path / "lr" / "meta" / "stats.json"))["observation.image"]
    assert np.asarray(img["mean"]).shape == (3, 1, 1) and 0 < np.asarray(img["mean"]).min() < 1
    back, _ = lerobot.load(str(tmp_path / "lr"))
    assert back["obs.pixels"].shape == arrays["obs.pixels"].shape
    err = np.abs(back["obs.pixels"].astype(int)[:, None] - arrays["obs.pixels"][None].astype(int)).mean((2, 3, 4))
    assert err.diagonal().max() < 3  # H.264 is lossy, a little
    assert (err.argmin(1) == np.arange(len(err))).all()  # frame t is frame t: no shift between episodes
    np.testing.assert_array_equal(back["obs.agent_pos"], arrays["obs.agent_pos"])


def test_camera_images_keep_lerobots_images_name(tmp_path):
    """An ALOHA obs_type="pixels" dataset stores one key per camera (obs.top); LeRobot names it
    observation.images.top, and it comes back under our key."""
    arrays = _pixel_demos(tmp_path / "demos", key="obs.top")
    info = lerobot.export(str(tmp_path / "demos"), str(tmp_path / "lr"), fps=10, task="t")
    assert info["features"]["observation.images.top"]["dtype"] == "video" and "observation.top" not in info["features"]
    back, _ = lerobot.load(str(tmp_path / "lr"))
    assert back["obs.top"].shape == arrays["obs.top"].shape


def test_older_or_broken_datasets_are_refused(tmp_path):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v2.1", "fps": 10, "features": {}}))
    with pytest.raises(ValueError, match="v2.1.*convert_dataset_v21_to_v30"):
        lerobot.load(str(tmp_path))
    (tmp_path / "meta" / "info.json").write_text("{")
    with pytest.raises(ValueError, match="cannot read"):
        lerobot.load(str(tmp_path))
