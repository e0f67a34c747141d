"""Reading a ROS1 or ROS2 bag's camera, localization, IMU and action streams (rosbags' AnyReader).

:func:`read_streams` returns everything but the image data (camera stamps only), so a long
bag never sits in memory; :func:`iter_frames` reads the wanted camera frames afterwards.
Every failure is a :class:`~gvfrl.bags.errors.BagError` naming the bag, topic and time.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from .config import BagTopicsConfig, StreamConfig
from .errors import BagError
from .messages import make_typestore, normalize_msgtype, read_field

__all__ = ["BagStreams", "CAMERA_TYPES", "read_streams", "iter_frames", "bag_name", "open_reader"]

CAMERA_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")


def bag_name(path) -> str:
    """The bag's name: file stem (ROS1 ``x.bag``) or folder name (ROS2)."""
    p = Path(path)
    return p.stem if p.suffix == ".bag" else p.name


@dataclass
class BagStreams:
    """One bag's streams, times in s since the bag's start (``start_ns``).

    camera_t: (F,) frame stamps; pose: (P, 4) [t, x, y, yaw]; action: (A, 3) [t, steer, speed];
    imu: (I, 1 + k) [t, the k mapped IMU fields in ``imu_fields`` order] (empty when the bag
    has no IMU topic).
    """

    path: str
    start_ns: int
    duration_s: float
    camera_t: np.ndarray
    pose: np.ndarray
    action: np.ndarray
    imu: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    imu_fields: tuple = ()
    camera_type: str = "sensor_msgs/msg/CompressedImage"

    @property
    def imu_t(self) -> np.ndarray:
        """(I,) IMU stamps (s)."""
        return self.imu[:, 0]


def open_reader(path, topics: BagTopicsConfig):
    """An opened ``AnyReader`` on ``path``; unreadable bags raise :class:`BagError`."""
    from rosbags.highlevel import AnyReader

    p = Path(path)
    if not p.exists():
        raise BagError(p, "no such bag file or folder")
    ros2 = p.suffix != ".bag"
    try:
        reader = AnyReader([p], default_typestore=make_typestore(2 if ros2 else 1, topics.msg_defs))
        reader.open()
    except Exception as err:  # rosbags raises several types for corrupt/truncated files
        raise BagError(p, f"cannot open bag ({type(err).__name__}: {err})") from err
    return reader


def _read_error(bag, err: Exception, what: str, start: int, t_bag: int, topic: str | None = None) -> BagError:
    """A BagError for an exception raised while reading messages; an MCAP chunk checksum
    mismatch names the damaged chunk's message time range (s since the bag's start)."""
    if "checksum" in str(err).lower():
        from .mcap import chunk_crc_errors, mcap_files

        for f in mcap_files(bag):
            bad = chunk_crc_errors(f)
            if bad:
                c, why = bad[0]
                a, b = (c.start_ns - start) * 1e-9, (c.end_ns - start) * 1e-9
                more = f" (and {len(bad) - 1} more chunks)" if len(bad) > 1 else ""
                return BagError(bag, f"MCAP chunk at byte {c.offset} of {f.name}, messages {a:.3f} s to {b:.3f} s: "
                                f"checksum mismatch ({why}){more}; the bag is damaged", time=a)
    return BagError(bag, f"cannot read {what} ({type(err).__name__}: {err}); truncated or corrupt?", topic=topic,
                    time=(t_bag - start) * 1e-9)


def _connection(reader, s: StreamConfig, name: str, bag) -> object | None:
    if not s.topic:
        return None
    conns = [c for c in reader.connections if c.topic == s.topic]
    if not conns:
        if not s.required:
            return None
        have = sorted({c.topic for c in reader.connections})
        raise BagError(bag, f"{name} topic missing; the bag has {have}", topic=s.topic)
    want = normalize_msgtype(s.msgtype)
    conn = conns[0]
    if normalize_msgtype(conn.msgtype) != want:
        raise BagError(bag, f"{name} topic has message type {conn.msgtype!r}, config bags.{name}.msgtype "
                       f"expects {s.msgtype!r}", topic=s.topic)
    if name == "camera" and want not in CAMERA_TYPES:
        raise BagError(bag, f"unknown camera message type {conn.msgtype!r}; supported: {CAMERA_TYPES}",
                       topic=s.topic)
    if want not in reader.typestore.types:
        raise BagError(bag, f"unknown message type {conn.msgtype!r} (no definition in the bag or in "
                       "bags.msg_defs)", topic=s.topic)
    return conn


def _stamp(msg, t_bag: int, s: StreamConfig, bag, start_ns: int) -> int:
    if s.stamp == "bag":
        return t_bag
    h = getattr(msg, "header", None)
    if h is None:
        raise BagError(bag, "message type has no header; set stamp: bag for this stream", topic=s.topic,
                       time=(t_bag - start_ns) * 1e-9)
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


def _raw_header_stamp(raw, ros2: bool) -> int | None:
    """``header.stamp`` (ns) read straight from a serialized message whose first field is a
    ``std_msgs/Header`` (no deserialization of the image data); None if not decodable.

    ROS1: ``uint32 seq, uint32 sec, uint32 nsec`` little-endian at bytes 0..12; ROS2 CDR: a
    4-byte encapsulation header (little-endian kind 0x0001) then ``int32 sec, uint32 nanosec``.
    """
    if len(raw) < 12:
        return None
    if ros2:
        if raw[1] != 1:  # not little-endian CDR
            return None
        sec, nsec = struct.unpack_from("<iI", raw, 4)
    else:
        sec, nsec = struct.unpack_from("<II", raw, 4)
    return sec * 1_000_000_000 + nsec


def read_streams(path, topics: BagTopicsConfig) -> BagStreams:
    """Read the stamps and values of every configured stream of one bag (no image data kept).

    Raises:
        BagError: unreadable/truncated bag, missing required topic, wrong or unknown message
            type, a field the mapping names but the message lacks, decreasing stamps.
    """
    bag = Path(path)
    reader = open_reader(bag, topics)
    try:
        start = int(reader.start_time)
        conns = {n: _connection(reader, getattr(topics, n), n, bag) for n in ("camera", "pose", "imu", "action")}
        by_id = {c.id: n for n, c in conns.items() if c is not None}
        rows = {n: [] for n in by_id.values()}
        imu_keys = tuple(sorted(topics.imu.fields))
        last = {n: None for n in by_id.values()}
        t_bag = start
        try:
            for conn, t_bag, raw in reader.messages(connections=[c for c in conns.values() if c is not None]):
                name = by_id[conn.id]
                s = getattr(topics, name)
                t = None
                if name == "camera":  # stamps only: skip deserializing the image
                    t = t_bag if s.stamp == "bag" else _raw_header_stamp(raw, reader.is2)
                if t is None:
                    msg = reader.deserialize(raw, conn.msgtype)
                    t = _stamp(msg, t_bag, s, bag, start)
                if last[name] is not None and t < last[name]:
                    raise BagError(bag, f"non-monotonic {s.stamp} stamps: {(t - start) * 1e-9:.6f} s after "
                                   f"{(last[name] - start) * 1e-9:.6f} s", topic=s.topic, time=(t - start) * 1e-9)
                last[name] = t
                if name == "camera":
                    rows[name].append((t - start,))
                else:
                    keys = {"pose": ("x", "y", "yaw"), "action": ("steer", "speed"), "imu": imu_keys}[name]
                    try:
                        rows[name].append((t - start, *(read_field(msg, s.fields[k]) for k in keys)))
                    except (AttributeError, TypeError, ValueError) as err:
                        raise BagError(bag, f"field mapping bags.{name}.fields: {err}", topic=s.topic,
                                       time=(t - start) * 1e-9) from err
        except BagError:
            raise
        except Exception as err:
            raise _read_error(bag, err, "messages", start, t_bag) from err
        duration = (int(reader.end_time) - start) * 1e-9
    finally:
        reader.close()

    def arr(name, width):
        r = rows.get(name, [])
        a = np.asarray(r, dtype=np.float64).reshape(len(r), width)
        a[:, 0] *= 1e-9
        return a

    out = BagStreams(
        path=str(bag),
        start_ns=start,
        duration_s=duration,
        camera_t=arr("camera", 1)[:, 0],
        pose=arr("pose", 4),
        action=arr("action", 3),
        imu=arr("imu", 1 + len(imu_keys)),
        imu_fields=imu_keys,
        camera_type=normalize_msgtype(topics.camera.msgtype),
    )
    for name, n in (("camera", len(out.camera_t)), ("pose", len(out.pose)), ("action", len(out.action))):
        if n == 0:
            raise BagError(bag, f"no {name} messages", topic=getattr(topics, name).topic)
    return out


def iter_frames(path, topics: BagTopicsConfig, wanted: np.ndarray) -> Iterator[tuple[int, float, object]]:
    """Yield ``(frame_index, stamp_s, msg)`` for the camera frames whose indices (in stamp order,
    as counted by :func:`read_streams`) are in ``wanted``."""
    bag = Path(path)
    want = set(int(i) for i in np.unique(wanted))
    reader = open_reader(bag, topics)
    try:
        start = int(reader.start_time)
        conn = _connection(reader, topics.camera, "camera", bag)
        i = -1
        t_bag = start
        try:
            for _, t_bag, raw in reader.messages(connections=[conn]):
                i += 1
                if i in want:
                    msg = reader.deserialize(raw, conn.msgtype)
                    t = _stamp(msg, t_bag, topics.camera, bag, start)
                    yield i, (t - start) * 1e-9, msg
        except BagError:
            raise
        except Exception as err:
            raise _read_error(bag, err, "camera frames", start, t_bag, topics.camera.topic) from err
    finally:
        reader.close()
