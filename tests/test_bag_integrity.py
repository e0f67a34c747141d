"""Data integrity: checked frame decoding, corrupt frames left out like dropped frames, value
checks of poses/actions/IMU, MCAP chunk CRCs, and removal of a killed run's leftovers."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from gvfrl.bags.build import build_dataset
from gvfrl.bags.config import BagTopicsConfig, GridConfig, ImageConfig, StreamConfig
from gvfrl.bags.errors import BagError
from gvfrl.bags.images import (
    FrameError,
    decode_checked,
    decode_compressed,
    decode_fast,
    decode_reference,
    image_msg_to_gray,
)
from gvfrl.bags.labels import save_waypoints
from gvfrl.bags.mcap import chunk_crc_errors, iter_chunks, mcap_files
from gvfrl.bags.sync import interpolate_poses
from gvfrl.bags.synthetic import (
    circle_waypoints,
    small_image_config,
    synthetic_frame,
    synthetic_process_config,
    write_synthetic_bag,
)
from gvfrl.bags.writer import BagWriter
from gvfrl.data.dataset import open_dataset

REPO = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000
SMALL = small_image_config()


def ns(s):
    return T0 + int(round(s * 1e9))


def jpeg(k, cfg=SMALL, q=90):
    return cv2.imencode(".jpg", synthetic_frame(k, cfg), [cv2.IMWRITE_JPEG_QUALITY, q])[1].tobytes()


def damaged(data):
    """A JPEG cut in its entropy-coded data, with an EOI appended (passes the structure check)."""
    return data[: len(data) // 2] + b"\xff\xd9"


# -- frames ---------------------------------------------------------------------------------------------
def test_checked_decode_is_pixel_identical_and_rejects_damage():
    cfg = ImageConfig()
    data = jpeg(3, cfg)
    np.testing.assert_array_equal(decode_checked(data, cfg), decode_fast(data, cfg))
    np.testing.assert_array_equal(decode_checked(data, cfg, reduce=8), decode_fast(data, cfg, reduce=8))
    ref = ImageConfig(fast=False)
    np.testing.assert_array_equal(decode_compressed(np.frombuffer(data, np.uint8), ref), decode_reference(data, ref))
    with pytest.raises(FrameError, match=r"truncated JPEG: no EOI marker"):
        decode_compressed(data[: len(data) // 2], cfg)
    with pytest.raises(FrameError, match=r"truncated JPEG: no EOI marker"):
        decode_compressed(data[: len(data) // 2] + bytes(64), cfg)  # cut, then zero-filled
    np.testing.assert_array_equal(decode_compressed(data + bytes(16), cfg), decode_fast(data, cfg))  # padded
    with pytest.raises(FrameError, match=r"neither a JPEG nor a PNG"):
        decode_compressed(data[2:], cfg)
    assert decode_fast(damaged(data), cfg).shape == (60, 120)  # OpenCV takes it: the problem
    for c in (cfg, ref):
        with pytest.raises(FrameError, match=r"corrupt JPEG data \("):
            decode_compressed(damaged(data), c)
    with pytest.raises(ValueError, match="frame is 1920x540, image config expects 1920x1080"):
        decode_compressed(cv2.imencode(".jpg", synthetic_frame(3, cfg)[:540])[1].tobytes(), cfg)


def test_png_frames_are_checked():
    png = cv2.imencode(".png", synthetic_frame(2, SMALL))[1].tobytes()
    np.testing.assert_array_equal(decode_compressed(png, SMALL), decode_fast(png, SMALL))
    with pytest.raises(FrameError, match="truncated PNG: no IEND"):
        decode_compressed(png[:-20], SMALL)
    flipped = bytearray(png)
    flipped[len(png) // 2] ^= 0x10  # inside IDAT: libpng's chunk CRC catches it
    with pytest.raises(FrameError, match="cannot decode"):
        decode_compressed(bytes(flipped), SMALL)


class _Img:
    def __init__(self, img, enc, pad=0, cut=0):
        self.height, self.width = img.shape[:2]
        self.encoding = enc
        ch = 1 if img.ndim == 2 else img.shape[2]
        self.step = self.width * ch + pad
        buf = np.zeros((self.height, self.step), np.uint8)
        buf[:, : self.width * ch] = img.reshape(self.height, -1)
        self.data = buf.reshape(-1)[: buf.size - cut]


def test_raw_image_lengths_are_checked():
    bgr = synthetic_frame(1, SMALL)
    assert image_msg_to_gray(_Img(bgr, "bgr8", pad=4), SMALL).shape == SMALL.out_hw
    with pytest.raises(FrameError, match=r"raw image data is 248830 bytes, step 1152 x height 216 = 248832"):
        image_msg_to_gray(_Img(bgr, "bgr8", cut=2), SMALL)
    short = _Img(bgr, "bgr8")
    short.step = 384  # a mono8 step with bgr8 data
    short.data = short.data[: 384 * 216]
    with pytest.raises(FrameError, match=r"raw image step 384 < width 384 x 3 channels"):
        image_msg_to_gray(short, SMALL)


def _frame_bag(path, bad=None, drop=None, n=15):
    with BagWriter(path, "ros1", BagTopicsConfig()) as w:
        for k in range(n):
            t = 0.1 * k
            if k != drop:
                w.write_jpeg(ns(t), ns(t), damaged(jpeg(k)) if k == bad else jpeg(k))
            w.write_pose(ns(t), ns(t), 1.5, 0.02 * k, np.pi / 2)
            w.write_action(ns(t), ns(t), 0.01 * k, 0.3)


def _process(tmp_path, inputs, name="ds", **kw):
    save_waypoints(tmp_path / "c.csv", circle_waypoints())
    cfg = synthetic_process_config(inputs, tmp_path / name, tmp_path / "c.csv", **kw)
    meta = build_dataset(cfg, verbose=False)
    return open_dataset(tmp_path / name)[0], meta


def test_corrupt_frame_is_left_out_like_a_dropped_frame(tmp_path):
    """skip_bad_frames: the dataset equals the one of the same bag with the frame not recorded
    (segment split, labels, last_action); the other bag's rows move and keep their pixels."""
    for d in ("bad", "drop"):
        (tmp_path / d).mkdir()
        write_synthetic_bag(tmp_path / d / "b_good.bag", seconds=1.5, image=SMALL)
    _frame_bag(tmp_path / "bad" / "a_frames.bag", bad=9)
    _frame_bag(tmp_path / "drop" / "a_frames.bag", drop=9)
    with pytest.raises(BagError, match=r"a_frames\.bag, topic /camera/image_color/compressed, t=0\.900 s: "
                                       r"camera frame 9: corrupt JPEG data"):
        _process(tmp_path, [tmp_path / "bad"])
    got, meta = _process(tmp_path, [tmp_path / "bad"], skip_bad_frames=True)
    want, meta_d = _process(tmp_path, [tmp_path / "drop"], name="ds_drop")
    for k in got.keys():
        assert torch.equal(got[k], want[k]), k
    a = meta["bags"][0]
    assert a["bad_frames"] == 1 and a["bad_frame_list"][0].startswith("frame 9, t=0.900 s: corrupt JPEG data")
    assert a["rows"] == 14 and a["segments"] == 2 and meta_d["bags"][0]["bad_frames"] == 0
    assert got["done"][:14].nonzero().flatten().tolist() == [8, 13]
    alone, _ = _process(tmp_path, [tmp_path / "bad" / "b_good.bag"], name="ds_b")
    assert torch.equal(got["pixels"][14:], alone["pixels"])
    meta_file = json.loads((tmp_path / "ds" / "meta.json").read_text())
    assert meta_file["bags"][0]["bad_frames"] == 1
    header, row = (tmp_path / "ds" / "summary.txt").read_text().splitlines()[:2]
    assert row.split()[header.split().index("bad_frames")] == "1"


def test_all_frames_corrupt_is_a_named_error(tmp_path):
    with BagWriter(tmp_path / "z.bag", "ros1", BagTopicsConfig()) as w:
        for k in range(5):
            w.write_jpeg(ns(0.1 * k), ns(0.1 * k), damaged(jpeg(k)))
            w.write_pose(ns(0.1 * k), ns(0.1 * k), 1.5, 0.0, np.pi / 2)
            w.write_action(ns(0.1 * k), ns(0.1 * k), 0.0, 0.3)
    with pytest.raises(BagError, match=r"z\.bag.*(all 5 camera frames are corrupt|no synchronized rows)"):
        _process(tmp_path, [tmp_path / "z.bag"], skip_bad_frames=True)
    assert not (tmp_path / "ds").exists() and not list(tmp_path.glob("ds.tmp-*"))


# -- values ---------------------------------------------------------------------------------------------
def _value_bag(path, pose=None, action=None, imu=None, n=15):
    """Poses, frames, actions and IMU at every 0.1 s (grid times); ``pose``/``action``/``imu``:
    {k: replacement values} for message k."""
    with BagWriter(path, "ros1", BagTopicsConfig()) as w:
        for k in range(n):
            t = 0.1 * k
            w.write_jpeg(ns(t), ns(t), jpeg(k))
            w.write_pose(ns(t), ns(t), *(pose or {}).get(k, (1.5, 0.02 * k, np.pi / 2)))
            w.write_action(ns(t), ns(t), *(action or {}).get(k, (0.0, 0.3)))
            w.write_imu(ns(t), ns(t), **dict(zip(("yaw_rate", "accel_x"), (imu or {}).get(k, (0.1, 0.0)))))


def _stamps(td):
    return np.round(td["stamp"].numpy(), 3).tolist()


def test_non_finite_pose(tmp_path):
    _value_bag(tmp_path / "p.bag", pose={5: (np.nan, 0.1, np.pi / 2)})
    with pytest.raises(BagError, match=r"p\.bag, topic /amcl_pose, t=0\.500 s: pose is not finite: x=nan"):
        _process(tmp_path, [tmp_path / "p.bag"])
    td, meta = _process(tmp_path, [tmp_path / "p.bag"], skip_bad_frames=True)
    # the break (0.4, 0.6]: steps 0.5 and 0.6 left out, the segment splits after 0.4
    assert _stamps(td) == [round(0.1 * k, 3) for k in range(15) if k not in (5, 6)]
    assert meta["bags"][0]["bad_poses"] == 1 and meta["bags"][0]["segments"] == 2
    assert td["done"].nonzero().flatten().tolist() == [4, 12]


def test_pose_jump(tmp_path):
    _value_bag(tmp_path / "j.bag", pose={7: (3.5, 0.14, np.pi / 2)})  # 2 m off for one message
    with pytest.raises(BagError, match=r"j\.bag, topic /amcl_pose, t=0\.700 s: pose jumps 2\.000 m and 0\.000 rad in "
                                       r"0\.100 s \(limits: checks\.max_pose_speed=5 m/s"):
        _process(tmp_path, [tmp_path / "j.bag"])
    td, meta = _process(tmp_path, [tmp_path / "j.bag"], skip_bad_frames=True)
    assert _stamps(td) == [round(0.1 * k, 3) for k in range(15) if k not in (7, 8)]
    assert meta["bags"][0]["pose_jumps"] == 2 and (td["speed"] < 0.5).all()
    # a yaw flip is a jump too
    _value_bag(tmp_path / "y.bag", pose={7: (1.5, 0.14, -np.pi / 2)})
    with pytest.raises(BagError, match=r"y\.bag, topic /amcl_pose, t=0\.700 s: pose jumps 0\.020 m and 3\.142 rad"):
        _process(tmp_path, [tmp_path / "y.bag"], name="ds_y")


def test_close_stamps_do_not_count_as_jumps(tmp_path):
    """Two poses 1 ms apart and 4 cm apart: 40 m/s over dt, 0.4 m/s over the 0.1 s floor."""
    with BagWriter(tmp_path / "c.bag", "ros1", BagTopicsConfig()) as w:
        for k in range(15):
            t = 0.1 * k
            w.write_jpeg(ns(t), ns(t), jpeg(k))
            w.write_pose(ns(t), ns(t), 1.5, 0.02 * k, np.pi / 2)
            w.write_pose(ns(t + 0.001), ns(t + 0.001), 1.54, 0.02 * k, np.pi / 2)
            w.write_action(ns(t), ns(t), 0.0, 0.3)
    _, meta = _process(tmp_path, [tmp_path / "c.bag"])
    assert meta["bags"][0]["rows"] == 15 and meta["bags"][0]["pose_jumps"] == 0


def test_bad_action_and_imu(tmp_path):
    _value_bag(tmp_path / "a.bag", action={3: (np.nan, 0.3)})
    with pytest.raises(BagError, match=r"a\.bag, topic /cmd_drive, t=0\.300 s: action value out of range: steer=nan"):
        _process(tmp_path, [tmp_path / "a.bag"])
    td, meta = _process(tmp_path, [tmp_path / "a.bag"], skip_bad_frames=True)
    assert _stamps(td) == [round(0.1 * k, 3) for k in range(15) if k != 3]  # the NaN is never held
    assert meta["bags"][0]["bad_actions"] == 1
    _value_bag(tmp_path / "s.bag", action={3: (0.0, 1e6)})
    with pytest.raises(BagError, match=r"t=0\.300 s: action value out of range: speed=1000000\.0 \(limit 10\)"):
        _process(tmp_path, [tmp_path / "s.bag"], name="ds_s")
    _value_bag(tmp_path / "i.bag", imu={4: (np.inf, 0.0)})
    with pytest.raises(BagError, match=r"i\.bag, topic /imu/data, t=0\.400 s: IMU value out of range: accel_x=0\.0|"
                                       r"i\.bag, topic /imu/data, t=0\.400 s: IMU value out of range: yaw_rate=inf"):
        _process(tmp_path, [tmp_path / "i.bag"], name="ds_i")
    td, meta = _process(tmp_path, [tmp_path / "i.bag"], name="ds_i", skip_bad_frames=True)
    assert meta["bags"][0]["bad_imu"] == 1 and meta["bags"][0]["imu_msgs"] == 14 and meta["bags"][0]["rows"] == 15


def test_breaks_split_even_between_grid_steps():
    t = np.arange(0.0, 1.01, 0.05)
    x = t.copy()
    grid = np.arange(0.0, 1.01, 0.1)
    *_, valid, _ = interpolate_poses(t, x, x * 0, x * 0, grid, 1.0, breaks=[(0.4, 0.6)])
    assert np.flatnonzero(~valid).tolist() == [5, 6]  # (0.4, 0.6]
    *_, valid, _ = interpolate_poses(t, x, x * 0, x * 0, grid, 1.0, breaks=[(0.42, 0.47)])
    assert np.flatnonzero(~valid).tolist() == [5]  # no step inside: the next step goes
    *_, valid, _ = interpolate_poses(t, x, x * 0, x * 0, grid, 1.0)
    assert valid.all()


# -- MCAP chunk CRCs ------------------------------------------------------------------------------------
def test_mcap_chunk_crc_mismatch_names_the_chunk(tmp_path):
    topics = BagTopicsConfig()
    topics.camera = StreamConfig(topic="/camera/image_raw", msgtype="sensor_msgs/msg/Image")
    img = ImageConfig(width=128, height=72, crop_w=64, crop_h=36, top=4, factor=2)
    write_synthetic_bag(tmp_path / "m", fmt="ros2_mcap", seconds=8.0, image=img, topics=topics, raw_images=True)
    f = mcap_files(tmp_path / "m")[0]
    buf = f.read_bytes()
    chunks = list(iter_chunks(buf))
    assert len(chunks) >= 2 and all(c.crc for c in chunks) and chunk_crc_errors(f) == []
    c = chunks[1]
    b = bytearray(buf)
    b[c.data_offset + c.data_size // 2] ^= 0x01  # one bit in the middle of raw pixel data
    f.write_bytes(bytes(b))
    a, z = (c.start_ns - T0) * 1e-9, (c.end_ns - T0) * 1e-9
    with pytest.raises(BagError, match=rf"m, t={a:.3f} s: MCAP chunk at byte {c.offset} of m\.mcap, messages "
                                       rf"{a:.3f} s to {z:.3f} s: checksum mismatch \(CRC32 [0-9a-f]+ != "):
        _process(tmp_path, [tmp_path / "m"], image=img, bags=topics)


# -- leftovers of killed runs ------------------------------------------------------------------------------
STALL = """
import pathlib, sys, time
import gvfrl.bags.build as b
from gvfrl.bags.synthetic import synthetic_process_config

def stall(*a, **k):
    pathlib.Path(sys.argv[3]).write_text("filling")
    time.sleep(120)

b.fill_bag = stall
b.build_dataset(synthetic_process_config([sys.argv[1]], sys.argv[2], sys.argv[4]), verbose=False)
"""


def _state(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return None


@pytest.mark.slow
def test_leftovers_of_a_killed_run_are_removed_and_live_ones_kept(tmp_path):
    write_synthetic_bag(tmp_path / "x.bag", seconds=1.0, image=SMALL)
    save_waypoints(tmp_path / "c.csv", circle_waypoints())
    out, flag = tmp_path / "ds", tmp_path / "flag"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    child = subprocess.Popen([sys.executable, "-c", STALL, str(tmp_path / "x.bag"), str(out), str(flag),
                              str(tmp_path / "c.csv")], env=env)
    live = subprocess.Popen(["sleep", "60"])
    try:
        t = time.time()
        while not flag.exists() and child.poll() is None and time.time() - t < 120:
            time.sleep(0.05)
        assert flag.exists(), "the child never reached pass 2"
        killed = tmp_path / f"ds.tmp-{child.pid}"
        assert killed.is_dir() and (killed / "owner.json").exists()
        child.kill()  # SIGKILL; not reaped yet: a zombie counts as gone
        t = time.time()
        while _state(child.pid) != "Z" and time.time() - t < 10:
            time.sleep(0.01)
        running = tmp_path / f"ds.tmp-{live.pid}"
        running.mkdir()
        foreign = tmp_path / "ds.tmp-999999999"
        foreign.mkdir()
        (foreign / "owner.json").write_text(json.dumps({"pid": 999999999, "host": socket.gethostname() + "-other"}))
        gone = tmp_path / "ds.tmp-999999998"
        gone.mkdir()
        cfg = synthetic_process_config([tmp_path / "x.bag"], out, tmp_path / "c.csv")
        build_dataset(cfg, verbose=False)
        assert not killed.exists() and not gone.exists()
        assert running.is_dir() and foreign.is_dir() and open_dataset(out)[1]["complete"]
        assert not (out / "owner.json").exists()
        # an <out>.old-<pid> of a dead run goes once <out> exists
        old = tmp_path / f"ds.old-{child.pid}"
        old.mkdir()
        cfg.overwrite = True
        build_dataset(cfg, verbose=False)
        assert not old.exists() and running.is_dir()
    finally:
        for p in (child, live):
            p.kill()
            p.wait()
