"""Bad input: each case is a BagError naming the bag, the topic and the time; skip_bad_bags."""

import cv2
import numpy as np
import pytest

from gvfrl.bags.build import build_dataset
from gvfrl.bags.config import BagTopicsConfig, StreamConfig
from gvfrl.bags.errors import BagError
from gvfrl.bags.labels import save_waypoints
from gvfrl.bags.synthetic import (
    circle_waypoints,
    small_image_config,
    synthetic_frame,
    synthetic_process_config,
    write_synthetic_bag,
)
from gvfrl.bags.writer import BagWriter
from gvfrl.data.dataset import open_dataset

T0 = 1_700_000_000_000_000_000


def ns(s):
    return T0 + int(round(s * 1e9))


def write_custom(path, cam_t, pose_t, act_t, fmt="ros1", topics=None):
    img = small_image_config()
    jpg = cv2.imencode(".jpg", synthetic_frame(0, img))[1].tobytes()
    ev = [(t, "c") for t in cam_t] + [(t, "p") for t in pose_t] + [(t, "a") for t in act_t]
    with BagWriter(path, fmt, topics or BagTopicsConfig()) as w:
        for t, kind in sorted(ev, key=lambda e: e[0]):
            if kind == "c":
                w.write_jpeg(ns(t), ns(t), jpg)
            elif kind == "p":
                w.write_pose(ns(t), ns(t), 1.5, 0.0, np.pi / 2)
            else:
                w.write_action(ns(t), ns(t), 0.0, 0.3)


def process(tmp_path, inputs, **kw):
    save_waypoints(tmp_path / "c.csv", circle_waypoints())
    cfg = synthetic_process_config(inputs, tmp_path / "ds", tmp_path / "c.csv", **kw)
    return build_dataset(cfg, verbose=False)


def test_truncated_and_corrupt_bags(tmp_path):
    write_synthetic_bag(tmp_path / "t.bag", seconds=2.0, image=small_image_config())
    data = (tmp_path / "t.bag").read_bytes()
    (tmp_path / "t.bag").write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=r"bag .*t\.bag.*(cannot open|cannot read)") as e:
        process(tmp_path, [tmp_path / "t.bag"])
    assert e.value.bag.endswith("t.bag")
    (tmp_path / "g.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 20)
    with pytest.raises(BagError, match=r"g\.bag.*cannot open"):
        process(tmp_path, [tmp_path / "g.bag"])


def test_missing_topic(tmp_path):
    write_synthetic_bag(tmp_path / "m.bag", seconds=1.0, image=small_image_config())
    topics = BagTopicsConfig()
    topics.pose = StreamConfig(topic="/localization", msgtype=topics.pose.msgtype, fields=topics.pose.fields)
    with pytest.raises(BagError, match=r"m\.bag, topic /localization: pose topic missing; the bag has \[") as e:
        process(tmp_path, [tmp_path / "m.bag"], bags=topics)
    assert "/amcl_pose" in str(e.value)


def test_wrong_and_unknown_message_types(tmp_path):
    write_synthetic_bag(tmp_path / "w.bag", seconds=1.0, image=small_image_config())
    topics = BagTopicsConfig()
    topics.camera = StreamConfig(topic=topics.camera.topic, msgtype="sensor_msgs/Image")
    with pytest.raises(BagError, match=r"topic /camera/image_color/compressed: camera topic has message type "
                                       r"'sensor_msgs/msg/CompressedImage'"):
        process(tmp_path, [tmp_path / "w.bag"], bags=topics)
    # a camera topic of a type the processor cannot decode
    odd = BagTopicsConfig()
    odd.camera = StreamConfig(topic="/camera/info", msgtype="sensor_msgs/CameraInfo")
    with BagWriter(tmp_path / "u.bag", "ros1", odd) as w:
        from gvfrl.bags.writer import default_msg

        for k in range(5):
            w._emit("camera", ns(k * 0.1), ns(k * 0.1), default_msg(w.store, "sensor_msgs/msg/CameraInfo"))
            w.write_pose(ns(k * 0.1), ns(k * 0.1), 1.5, 0.0, 1.0)
            w.write_action(ns(k * 0.1), ns(k * 0.1), 0.0, 0.3)
    with pytest.raises(BagError, match=r"u\.bag, topic /camera/info: unknown camera message type 'sensor_msgs/msg/CameraInfo'"):
        process(tmp_path, [tmp_path / "u.bag"], bags=odd)


def test_non_monotonic_stamps(tmp_path):
    cam = np.arange(0, 2.0, 0.1)
    pose = [0.0, 0.15, 0.3, 0.25, 0.5, 0.7, 1.0, 1.5, 1.9]
    ev_topics = BagTopicsConfig()
    img = small_image_config()
    jpg = cv2.imencode(".jpg", synthetic_frame(0, img))[1].tobytes()
    with BagWriter(tmp_path / "n.bag", "ros1", ev_topics) as w:
        for i, t in enumerate(cam):
            w.write_jpeg(ns(t), ns(t), jpg)
            w.write_action(ns(t), ns(t), 0.0, 0.3)
        for i, t in enumerate(pose):  # bag time increases, header stamps do not
            w.write_pose(ns(0.01 * i + 0.001), ns(t), 1.5, 0.0, np.pi / 2)
    with pytest.raises(BagError, match=r"n\.bag, topic /amcl_pose, t=0\.250 s: non-monotonic header stamps: "
                                       r"0\.250000 s after 0\.300000 s") as e:
        process(tmp_path, [tmp_path / "n.bag"])
    assert e.value.topic == "/amcl_pose" and abs(e.value.time - 0.25) < 1e-9


def test_no_overlap_between_localization_and_camera(tmp_path):
    write_custom(tmp_path / "o.bag", cam_t=np.arange(0, 2.0, 0.1), pose_t=np.arange(5.0, 6.0, 0.15),
                 act_t=np.arange(0, 6.0, 0.1))
    with pytest.raises(BagError, match=r"o\.bag, topic /amcl_pose / /camera/image_color/compressed, t=5\.000 s: "
                                       r"localization \[5\.000, 5\.900\] s and camera \[0\.000, 1\.900\] s do not overlap"):
        process(tmp_path, [tmp_path / "o.bag"])


def test_skip_bad_bags_processes_the_rest(tmp_path):
    d = tmp_path / "bags"
    d.mkdir()
    write_synthetic_bag(d / "good.bag", seconds=2.0, image=small_image_config())
    write_custom(d / "bad.bag", cam_t=np.arange(0, 1.0, 0.1), pose_t=[5.0, 5.5], act_t=[0.0])
    with pytest.raises(BagError, match="bad.bag"):
        process(tmp_path, [d])
    meta = process(tmp_path, [d], skip_bad_bags=True)
    assert [b["bag"] for b in meta["bags"]] == ["good"]
    assert len(meta["skipped"]) == 1 and meta["skipped"][0]["bag"] == "bad"
    assert "do not overlap" in meta["skipped"][0]["reason"]
    td, meta2 = open_dataset(tmp_path / "ds")
    assert meta2["skipped"] == meta["skipped"] and td.batch_size[0] == 21
    assert "SKIPPED bad: " in (tmp_path / "ds" / "summary.txt").read_text()


def test_corrupt_frame_mid_bag(tmp_path):
    """A frame that does not decode: named with its time; with skip_bad_bags the bag's rows
    are removed from the already-allocated dataset."""
    d = tmp_path / "bags"
    d.mkdir()
    write_synthetic_bag(d / "a_good.bag", seconds=1.5, image=small_image_config())
    img = small_image_config()
    jpg = cv2.imencode(".jpg", synthetic_frame(0, img))[1].tobytes()
    with BagWriter(d / "b_bad.bag", "ros1", BagTopicsConfig()) as w:
        for k in range(15):
            t = 0.1 * k
            w.write_jpeg(ns(t), ns(t), jpg if k != 9 else b"\xff\xd8 not a jpeg")
            w.write_pose(ns(t), ns(t), 1.5, 0.01 * k, np.pi / 2)
            w.write_action(ns(t), ns(t), 0.0, 0.3)
    with pytest.raises(BagError, match=r"b_bad\.bag, topic /camera/image_color/compressed, t=0\.900 s: camera frame 9"):
        process(tmp_path, [d])
    meta = process(tmp_path, [d], skip_bad_bags=True)
    assert [b["bag"] for b in meta["bags"]] == ["a_good"] and meta["skipped"][0]["bag"] == "b_bad"
    td, _ = open_dataset(tmp_path / "ds")
    assert td.batch_size[0] == meta["bags"][0]["rows"] == 16
    assert set(td["bag_id"].tolist()) == {0}


def test_inputs_and_roads_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"inputs: '.*nothing\*\.bag' matches no bag"):
        process(tmp_path, [tmp_path / "nothing*.bag"])
    write_synthetic_bag(tmp_path / "x.bag", seconds=1.0, image=small_image_config())
    from gvfrl.bags.config import RoadSpec

    save_waypoints(tmp_path / "c.csv", circle_waypoints())
    with pytest.raises(BagError, match=r"x\.bag: no road pattern matches bag 'x'"):
        process(tmp_path, [tmp_path / "x.bag"], roads=[RoadSpec(pattern="oval_*", waypoints=str(tmp_path / "c.csv"))])
    with pytest.raises(ValueError, match=r"config field roads\[0\].direction='up'"):
        process(tmp_path, [tmp_path / "x.bag"], roads=[RoadSpec(waypoints=str(tmp_path / "c.csv"), direction="up")])
