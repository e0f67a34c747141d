"""Message types: typestores with ``ackermann_msgs`` added, type-name spelling, field access.

``ackermann_msgs`` is in none of rosbags' built-in typestores, so its ``.msg`` definitions are
registered here (from the ROS package's text) with ``rosbags.typesys.get_types_from_msg``.
Further types can come from the ``bags.msg_defs`` config (type name -> .msg text or file).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

from rosbags.typesys import Stores, get_typestore, get_types_from_msg

__all__ = [
    "ACKERMANN_MSGS",
    "normalize_msgtype",
    "make_typestore",
    "get_path",
    "quat_to_yaw",
    "yaw_to_quat",
    "read_field",
]

ACKERMANN_MSGS = {
    "ackermann_msgs/msg/AckermannDrive": (
        "float32 steering_angle\n"
        "float32 steering_angle_velocity\n"
        "float32 speed\n"
        "float32 acceleration\n"
        "float32 jerk\n"
    ),
    "ackermann_msgs/msg/AckermannDriveStamped": (
        "std_msgs/Header header\n"
        "ackermann_msgs/AckermannDrive drive\n"
    ),
}


def normalize_msgtype(name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type`` (rosbags' spelling for both ROS versions)."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3:
        return name.strip()
    raise ValueError(f"message type {name!r}: expected 'pkg/Type' or 'pkg/msg/Type'")


def _extra_types(msg_defs: Mapping[str, str] | None):
    typs = {}
    for name, text in ACKERMANN_MSGS.items():
        typs.update(get_types_from_msg(text, name))
    for name, text in (msg_defs or {}).items():
        p = Path(text)
        if "\n" not in text and p.suffix == ".msg":
            if not p.is_file():
                raise FileNotFoundError(f"bags.msg_defs[{name!r}]: no such .msg file {text!r}")
            text = p.read_text()
        typs.update(get_types_from_msg(text, normalize_msgtype(name)))
    return typs


def make_typestore(ros_version: int = 1, msg_defs: Mapping[str, str] | None = None):
    """rosbags typestore (Noetic for ROS1, Humble for ROS2) plus ackermann_msgs and ``msg_defs``."""
    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    store.register(_extra_types(msg_defs))
    return store


def get_path(msg, path: str):
    """``msg.a.b.c`` for ``path = "a.b.c"``; AttributeError names the missing part."""
    obj = msg
    for part in path.split("."):
        if not hasattr(obj, part):
            raise AttributeError(f"message {type(msg).__name__} has no field {path!r} (at {part!r})")
        obj = getattr(obj, part)
    return obj


def quat_to_yaw(q) -> float:
    """Yaw (rad) of a quaternion with fields x, y, z, w."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def yaw_to_quat(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` (rad) about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def read_field(msg, fmap) -> float:
    """``scale * value + offset`` of the field :class:`~gvfrl.bags.config.FieldMap` ``fmap``
    (a quaternion becomes its yaw first)."""
    v = get_path(msg, fmap.path)
    if hasattr(v, "w") and hasattr(v, "z"):
        v = quat_to_yaw(v)
    return fmap.scale * float(v) + fmap.offset
