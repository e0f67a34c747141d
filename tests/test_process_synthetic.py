"""Bags -> dataset on synthetic drives with analytic truth: format, ROS1 == ROS2, labels,
gaps, dropped frames, raw images, Twist mapping, parallel workers, atomic writes, the CLI."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from gvfrl.bags import build as build_mod
from gvfrl.bags.build import build_dataset
from gvfrl.bags.config import BagTopicsConfig, FieldMap, StreamConfig
from gvfrl.bags.images import preprocess_reference
from gvfrl.bags.labels import save_waypoints
from gvfrl.bags.synthetic import (
    CircleDrive,
    circle_waypoints,
    small_image_config,
    synthetic_process_config,
    write_synthetic_bag,
)
from gvfrl.data.dataset import DatasetError, open_dataset

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    img = small_image_config()
    for name, fmt in (("drive.bag", "ros1"), ("drive_sqlite", "ros2_sqlite3"), ("drive_mcap", "ros2_mcap")):
        sub = d / fmt
        sub.mkdir()
        write_synthetic_bag(sub / name, fmt, seconds=3.0, image=img, seed=4)
    save_waypoints(d / "circle.csv", circle_waypoints(1.5, 400))
    return d


def _load(cfg):
    build_dataset(cfg, verbose=False)
    return open_dataset(cfg.out)


def test_dataset_format_and_labels(bags, tmp_path):
    td, meta = _load(synthetic_process_config([bags / "ros1"], tmp_path / "ds", bags / "circle.csv"))
    n = meta["n_rows"]
    assert n == 31 and td.batch_size == (n,)
    assert td["pixels"].shape == (n, 1, 48, 96) and td["pixels"].dtype == torch.uint8
    for k in ("alpha", "beta", "speed"):
        assert td[k].dtype == torch.float32 and td[k].shape == (n,)
    assert td["action"].shape == (n, 2) and td["stamp"].dtype == torch.float64
    # one segment: done only on the last row; transitions are rows t -> t+1
    assert td["done"].tolist() == [False] * (n - 1) + [True]
    assert meta["n_transitions"] == n - 1
    np.testing.assert_allclose(np.diff(td["stamp"].numpy()), 0.1, atol=1e-9)
    np.testing.assert_array_equal(td["last_action"][1:].numpy(), td["action"][:-1].numpy())
    np.testing.assert_array_equal(td["last_action"][0].numpy(), td["action"][0].numpy())
    # labels against the analytic drive (poses at irregular ~7 Hz, interpolated)
    alpha, beta, speed = CircleDrive().truth(td["stamp"].numpy())
    np.testing.assert_allclose(td["alpha"].numpy(), alpha, atol=0.01)
    np.testing.assert_allclose(td["beta"].numpy(), beta, atol=0.01)
    np.testing.assert_allclose(td["speed"].numpy(), speed, atol=0.015)
    # actions: the commands written at 10 Hz, held
    k = np.round(td["stamp"].numpy() / 0.1).astype(int)
    np.testing.assert_allclose(td["action"][:, 0].numpy(), 0.1 * np.sin(k / 5.0), atol=1e-6)
    b = meta["bags"][0]
    assert b["frames"] == 31 and b["gaps"] == 0 and b["dropped_frames"] == 0 and b["segments"] == 1
    assert meta["image"] == {"channels": 1, "height": 48, "width": 96, "dtype": "uint8"}
    assert (tmp_path / "ds" / meta["roads"][0]["waypoints"]).is_file()
    assert "TOTAL" in (tmp_path / "ds" / "summary.txt").read_text()
    # a second image copy is never stored
    assert sorted(td.keys()) == sorted(build_mod.KEYS)


def test_ros1_and_ros2_give_the_same_dataset(bags, tmp_path):
    out = {}
    for fmt in ("ros1", "ros2_sqlite3", "ros2_mcap"):
        out[fmt], _ = _load(synthetic_process_config([bags / fmt], tmp_path / fmt, bags / "circle.csv"))
    for fmt in ("ros2_sqlite3", "ros2_mcap"):
        for k in build_mod.KEYS:
            assert torch.equal(out["ros1"][k], out[fmt][k]), (fmt, k)


def test_pose_gap_and_dropped_frames_split_segments(tmp_path):
    img = small_image_config()
    write_synthetic_bag(tmp_path / "g.bag", seconds=4.0, image=img, pose_gaps=[(1.0, 2.5)], drop_frames=[33])
    save_waypoints(tmp_path / "c.csv", circle_waypoints(1.5, 400))
    td, meta = _load(synthetic_process_config([tmp_path / "g.bag"], tmp_path / "ds", tmp_path / "c.csv"))
    b = meta["bags"][0]
    assert b["gaps"] == 1 and b["dropped_frames"] == 1 and b["segments"] == 3
    st = td["stamp"].numpy()
    # no row inside the 1.5 s localization gap (last pose <= 1.0 s, next >= 2.5 s)
    assert not np.any((st > 1.0 + 0.1) & (st < 2.5 - 0.1))
    assert not np.any(np.isclose(st, 3.3))  # the dropped frame's step is absent
    ends = np.nonzero(td["done"].numpy())[0]
    assert len(ends) == 3 and ends[-1] == len(st) - 1
    gaps_at = np.nonzero(np.diff(st) > 0.15)[0]
    np.testing.assert_array_equal(ends[:-1], gaps_at)  # done exactly where the successor is missing
    alpha, beta, _ = CircleDrive().truth(st)
    np.testing.assert_allclose(td["alpha"].numpy(), alpha, atol=0.01)


def test_raw_images_and_twist_mapping(tmp_path):
    img = small_image_config()
    topics = BagTopicsConfig()
    topics.camera = StreamConfig(topic="/cam/raw", msgtype="sensor_msgs/Image")
    topics.action = StreamConfig(topic="/cmd_vel", msgtype="geometry_msgs/Twist", stamp="bag",
                                 fields={"steer": FieldMap("angular.z", scale=0.5), "speed": FieldMap("linear.x")})
    topics.imu.topic = ""
    sb = write_synthetic_bag(tmp_path / "r", "ros2_sqlite3", seconds=2.0, topics=topics, image=img, raw_images=True,
                             keep_frames=True, imu=False)
    save_waypoints(tmp_path / "c.csv", circle_waypoints(1.5, 400))
    td, meta = _load(synthetic_process_config([tmp_path / "r"], tmp_path / "ds", tmp_path / "c.csv", bags=topics))
    k = np.round(td["stamp"].numpy() / 0.1).astype(int)
    want = np.stack([preprocess_reference(sb.frames[i], img) for i in k])
    np.testing.assert_array_equal(td["pixels"][:, 0].numpy(), want)  # raw frames: exact
    np.testing.assert_allclose(td["action"][:, 0].numpy(), 0.1 * np.sin(k / 5.0), atol=1e-6)
    assert meta["bags"][0]["imu_msgs"] == 0


def test_two_workers_equal_one(bags, tmp_path):
    ins = [bags / "ros1", bags / "ros2_sqlite3"]
    one, _ = _load(synthetic_process_config(ins, tmp_path / "w1", bags / "circle.csv"))
    two, meta = _load(synthetic_process_config(ins, tmp_path / "w2", bags / "circle.csv", workers=2))
    assert meta["workers"] == 2
    for k in build_mod.KEYS:
        assert torch.equal(one[k], two[k]), k
    np.testing.assert_array_equal(two["bag_id"].numpy(), np.repeat([0, 1], 31))


def test_atomic_write_and_overwrite(bags, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    cfg = synthetic_process_config([bags / "ros1"], out, bags / "circle.csv")

    def crash(*a, **k):
        raise RuntimeError("simulated crash while writing pixels")

    monkeypatch.setattr(build_mod, "fill_bag", crash)
    with pytest.raises(Exception, match="simulated crash"):
        build_dataset(cfg, verbose=False)
    assert list(tmp_path.iterdir()) == []  # neither <out> nor <out>.tmp-<pid> is left
    monkeypatch.undo()
    build_dataset(cfg, verbose=False)
    with pytest.raises(FileExistsError, match="overwrite=true"):
        build_dataset(cfg, verbose=False)
    cfg.overwrite = True
    build_dataset(cfg, verbose=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    # a folder left by a killed run (no complete meta.json) is refused when opened
    part = tmp_path / f"ds.tmp-{os.getpid() + 1}"
    (part / "data").mkdir(parents=True)
    with pytest.raises(DatasetError, match="no meta.json"):
        open_dataset(part)
    (part / "meta.json").write_text(json.dumps({"format": "gvfrl-dataset"}))
    with pytest.raises(DatasetError, match="complete"):
        open_dataset(part)
    with pytest.raises(DatasetError, match="no such folder"):
        open_dataset(tmp_path / "nope")


def test_cli_runs_and_rejects_bad_values(bags, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    roads = f'roads=[{{pattern: "*", waypoints: {bags / "circle.csv"}}}]'
    args = [sys.executable, "-m", "gvfrl.process", f"inputs=[{bags / 'ros1'}]", f"out={tmp_path / 'ds'}", roads,
            "roads_file=null", "progress=false", "image.width=384", "image.height=216", "image.crop_w=192",
            "image.crop_h=108", "image.top=12", "image.factor=2"]
    r = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "wrote 31 rows" in r.stdout
    assert open_dataset(tmp_path / "ds")[1]["n_rows"] == 31
    bad = subprocess.run(args[:3] + ["grid.rate_hz=fast"], capture_output=True, text=True, cwd=tmp_path, env=env,
                         timeout=120)
    assert bad.returncode != 0 and "grid.rate_hz" in bad.stderr
    bad = subprocess.run(args + ["overwrite=true", "image.reduce=3"], capture_output=True, text=True, cwd=tmp_path,
                         env=env, timeout=120)
    assert bad.returncode != 0 and "image.reduce=3" in bad.stderr
