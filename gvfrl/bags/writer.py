"""Writing real ROS1 / ROS2 bags with rosbags' writers, through the topic/field mapping.

:class:`BagWriter` writes the four Jackal streams of a :class:`~gvfrl.bags.config.BagTopicsConfig`:
values are put at the configured field paths (the inverse of the reader's affine map), so a
bag written with a mapping is read back with the same mapping. Any message type of the
typestore works; its other fields are zero. MCAP bags get their chunk CRCs filled in
(:func:`gvfrl.bags.mcap.write_chunk_crcs`; rosbags' writer leaves them 0), so a reader can
detect damaged chunks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.typesys.base import Nodetype

from .config import BagTopicsConfig, StreamConfig
from .messages import get_path, make_typestore, normalize_msgtype, yaw_to_quat

__all__ = ["BagWriter", "default_msg", "bag_path_for", "FORMATS"]

FORMATS = ("ros1", "ros2_sqlite3", "ros2_mcap")

_NP = {
    "bool": np.bool_, "int8": np.int8, "uint8": np.uint8, "byte": np.uint8, "char": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def _default(store, node):
    kind, detail = node
    if kind == Nodetype.BASE:
        name = detail[0]
        if name == "string":
            return ""
        if name == "bool":
            return False
        return 0.0 if name.startswith("float") else 0
    if kind == Nodetype.NAME:
        return default_msg(store, detail)
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        sub, n = detail
        if sub[0] == Nodetype.BASE and sub[1][0] in _NP:
            return np.zeros(n if kind == Nodetype.ARRAY else 0, dtype=_NP[sub[1][0]])
        return [_default(store, sub) for _ in range(n if kind == Nodetype.ARRAY else 0)]
    raise TypeError(f"unsupported field node {node!r}")


def default_msg(store, msgtype: str):
    """A message of ``msgtype`` with every field zero/empty."""
    _, fields = store.fielddefs[msgtype]
    cls = store.types[msgtype]
    return cls(**{name: _default(store, node) for name, node in fields})


def _set_path(msg, path: str, value) -> None:
    head, _, last = path.rpartition(".")
    parent = get_path(msg, head) if head else msg
    cur = getattr(parent, last)
    if hasattr(cur, "w") and hasattr(cur, "z"):  # quaternion field: value is a yaw
        cur.x, cur.y, cur.z, cur.w = yaw_to_quat(float(value))
        return
    setattr(parent, last, type(cur)(value) if isinstance(cur, (int, float)) else value)


def bag_path_for(stem: Path, fmt: str) -> Path:
    """The bag path for a stem: ``stem.bag`` (ROS1) or the folder ``stem`` (ROS2)."""
    if fmt not in FORMATS:
        raise ValueError(f"bag format {fmt!r}: expected one of {FORMATS}")
    return stem.with_suffix(".bag") if fmt == "ros1" else stem


class BagWriter:
    """Write camera, pose, IMU and action messages to a new ROS1 or ROS2 bag.

    Args:
        path: ``.bag`` file (ROS1) or bag folder (ROS2); must not exist.
        fmt: ``ros1``, ``ros2_sqlite3`` or ``ros2_mcap``.
        topics: the topic/type/field mapping.
        chunk_bytes: ROS1 only: start a new chunk after this many bytes (rosbags' default 1 MiB;
            MCAP chunks are always 1 MiB in rosbags' writer).
    Every ``write_*`` takes the bag (receive) time and the header stamp in ns.
    """

    def __init__(self, path, fmt: str, topics: BagTopicsConfig, chunk_bytes: int | None = None):
        self.path = Path(path)
        self.fmt = fmt
        self.topics = topics
        self.ros_version = 1 if fmt == "ros1" else 2
        self.store = make_typestore(self.ros_version, topics.msg_defs)
        self._writer = None
        self._conns = {}
        self._seq = {}
        self.chunk_bytes = chunk_bytes

    def __enter__(self) -> "BagWriter":
        if self.fmt == "ros1":
            from rosbags.rosbag1 import Writer

            self._writer = Writer(self.path)
            if self.chunk_bytes:
                self._writer.chunk_threshold = int(self.chunk_bytes)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.SQLITE3 if self.fmt == "ros2_sqlite3" else StoragePlugin.MCAP
            self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._writer.open()
        for name in ("camera", "pose", "imu", "action"):
            s: StreamConfig = getattr(self.topics, name)
            if s.topic:
                mt = normalize_msgtype(s.msgtype)
                if mt not in self.store.types:
                    raise KeyError(f"bags.{name}.msgtype {s.msgtype!r} is not a known message type")
                self._conns[name] = self._writer.add_connection(s.topic, mt, typestore=self.store)
                self._seq[name] = 0
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()
        if self.fmt == "ros2_mcap":
            from .mcap import mcap_files, write_chunk_crcs

            for f in mcap_files(self.path):
                write_chunk_crcs(f)

    # -- low level -------------------------------------------------------------------------------
    def _emit(self, name: str, t_bag_ns: int, stamp_ns: int, msg) -> None:
        if hasattr(msg, "header"):
            msg.header.stamp.sec = int(stamp_ns // 1_000_000_000)
            msg.header.stamp.nanosec = int(stamp_ns % 1_000_000_000)
            if hasattr(msg.header, "seq"):
                msg.header.seq = self._seq[name]
        self._seq[name] += 1
        conn = self._conns[name]
        ser = self.store.serialize_ros1 if self.ros_version == 1 else self.store.serialize_cdr
        self._writer.write(conn, int(t_bag_ns), ser(msg, conn.msgtype))

    def _mapped(self, name: str, values: dict):
        s: StreamConfig = getattr(self.topics, name)
        msg = default_msg(self.store, normalize_msgtype(s.msgtype))
        for key, v in values.items():
            f = s.fields[key]
            _set_path(msg, f.path, (v - f.offset) / f.scale)
        return msg

    def has(self, name: str) -> bool:
        """Whether the stream ``name`` has a topic in this bag."""
        return name in self._conns

    # -- streams -------------------------------------------------------------------------------
    def write_jpeg(self, t_bag_ns: int, stamp_ns: int, data: bytes, fmt: str = "jpeg") -> None:
        """A ``sensor_msgs/CompressedImage`` frame of already-encoded bytes."""
        msg = default_msg(self.store, normalize_msgtype(self.topics.camera.msgtype))
        msg.format = fmt
        msg.data = np.frombuffer(data, dtype=np.uint8)
        self._emit("camera", t_bag_ns, stamp_ns, msg)

    def write_raw_image(self, t_bag_ns: int, stamp_ns: int, img: np.ndarray) -> None:
        """A ``sensor_msgs/Image`` frame: (H, W) mono8 or (H, W, 3) bgr8 uint8."""
        msg = default_msg(self.store, normalize_msgtype(self.topics.camera.msgtype))
        img = np.ascontiguousarray(img, dtype=np.uint8)
        msg.height, msg.width = int(img.shape[0]), int(img.shape[1])
        msg.encoding = "mono8" if img.ndim == 2 else "bgr8"
        msg.step = int(img.shape[1] * (1 if img.ndim == 2 else 3))
        msg.data = img.reshape(-1)
        self._emit("camera", t_bag_ns, stamp_ns, msg)

    def write_pose(self, t_bag_ns: int, stamp_ns: int, x: float, y: float, yaw: float) -> None:
        """A localization pose (m, m, rad)."""
        self._emit("pose", t_bag_ns, stamp_ns, self._mapped("pose", {"x": x, "y": y, "yaw": yaw}))

    def write_imu(self, t_bag_ns: int, stamp_ns: int, **values: float) -> None:
        """An IMU message with the mapped fields given (e.g. ``yaw_rate``, ``accel_x``)."""
        self._emit("imu", t_bag_ns, stamp_ns, self._mapped("imu", values))

    def write_action(self, t_bag_ns: int, stamp_ns: int, steer: float, speed: float) -> None:
        """A command: steering (rad) and target speed (m/s)."""
        self._emit("action", t_bag_ns, stamp_ns, self._mapped("action", {"steer": steer, "speed": speed}))
