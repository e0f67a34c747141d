"""Value checks of one bag's streams: non-finite or out-of-limit poses, actions and IMU samples.

:func:`check_streams` runs after :func:`gvfrl.bags.reader.read_streams` and before the
synchronization. By default the first bad sample is a :class:`BagError` naming the bag, the
topic, the time and the value; with ``skip_bad_frames`` bad samples are left out and counted:

* a pose with a non-finite x, y or yaw is dropped and the poses either side of it are not
  bridged (the grid steps between them are left out: the segment splits);
* a *pose jump* (two consecutive poses further apart than ``checks.max_pose_speed *
  max(dt, 1 / rate_hz)``, or turned by more than ``checks.max_pose_yaw_rate * max(dt, 1 /
  rate_hz)``) is not bridged either;
* an action with a non-finite or out-of-limit value is kept as NaN, so the grid steps that
  would hold it are left out (:func:`gvfrl.bags.sync.hold_actions`);
* an IMU sample with a non-finite or out-of-limit field is dropped (the IMU is only counted).

Camera frames are checked where they are decoded (:mod:`gvfrl.bags.images`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .config import ProcessConfig
from .errors import BagError
from .reader import BagStreams

__all__ = ["StreamChecks", "check_streams", "pose_jumps"]


@dataclass
class StreamChecks:
    """What :func:`check_streams` left out: counts per stream and the pose intervals (s, s)
    not to bridge (``breaks``, (B, 2))."""

    bad_poses: int = 0
    pose_jumps: int = 0
    bad_actions: int = 0
    bad_imu: int = 0
    breaks: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def counts(self) -> dict:
        """The counts, for the bag's summary."""
        return {"bad_poses": self.bad_poses, "pose_jumps": self.pose_jumps, "bad_actions": self.bad_actions,
                "bad_imu": self.bad_imu}


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def pose_jumps(pose: np.ndarray, max_speed: float, max_yaw_rate: float, rate_hz: float):
    """Indices i of the intervals (pose i, pose i+1) of a (P, 4) [t, x, y, yaw] array of finite
    poses that jump, with the distance (m), yaw change (rad) and the interval's dt (s)."""
    dt = np.diff(pose[:, 0])
    dist = np.hypot(np.diff(pose[:, 1]), np.diff(pose[:, 2]))
    dyaw = np.abs(_wrap(np.diff(pose[:, 3])))
    span = np.maximum(dt, 1.0 / rate_hz)
    bad = (dist > max_speed * span) | (dyaw > max_yaw_rate * span)
    i = np.nonzero(bad)[0]
    return i, dist[i], dyaw[i], dt[i]


def _finite_within(values: np.ndarray, limit: float) -> np.ndarray:
    return np.isfinite(values).all(1) & (np.abs(values) <= limit).all(1)


def _first_bad_value(values: np.ndarray, names, limit: float) -> str:
    for name, v in zip(names, values):
        if not np.isfinite(v) or abs(v) > limit:
            return f"{name}={float(v)!r}" + ("" if not np.isfinite(v) else f" (limit {limit:g})")
    return ""


def check_streams(s: BagStreams, cfg: ProcessConfig) -> tuple[BagStreams, StreamChecks]:
    """The streams without their bad samples (see the module docstring) and what was left out.

    Raises:
        BagError: the first bad sample, unless ``cfg.skip_bad_frames``.
    """
    bag, lim, skip, topics = s.path, cfg.checks, cfg.skip_bad_frames, cfg.bags
    out = StreamChecks()

    def fail(topic, t, reason):
        raise BagError(bag, reason + " (skip_bad_frames=true leaves such samples out)", topic=topic, time=float(t))

    # poses: non-finite samples
    pose = s.pose
    ok = np.isfinite(pose[:, 1:]).all(1)
    if not ok.all():
        k = int(np.argmin(ok))
        if not skip:
            fail(topics.pose.topic, pose[k, 0], "pose is not finite: " + ", ".join(
                f"{n}={float(v)!r}" for n, v in zip(("x", "y", "yaw"), pose[k, 1:])))
        out.bad_poses = int((~ok).sum())
        idx = np.arange(len(pose))
        prev = np.maximum.accumulate(np.where(ok, idx, -1))  # last finite pose at or before
        for k in np.nonzero(~ok)[0]:
            a = prev[k]
            nxt = np.nonzero(ok[k:])[0]
            if a >= 0 and len(nxt):
                out.breaks = np.vstack([out.breaks, [pose[a, 0], pose[k + nxt[0], 0]]])
        pose = pose[ok]
    # poses: jumps between consecutive finite poses
    i, dist, dyaw, dt = pose_jumps(pose, lim.max_pose_speed, lim.max_pose_yaw_rate, cfg.grid.rate_hz)
    if len(i):
        if not skip:
            fail(topics.pose.topic, pose[i[0] + 1, 0],
                 f"pose jumps {dist[0]:.3f} m and {dyaw[0]:.3f} rad in {dt[0]:.3f} s (limits: checks.max_pose_speed="
                 f"{lim.max_pose_speed:g} m/s, checks.max_pose_yaw_rate={lim.max_pose_yaw_rate:g} rad/s over "
                 f"max(dt, 1/rate_hz))")
        out.pose_jumps = int(len(i))
        out.breaks = np.vstack([out.breaks, np.stack([pose[i, 0], pose[i + 1, 0]], 1)])
    if len(out.breaks):
        out.breaks = np.unique(out.breaks, axis=0)
    # actions: non-finite / out of limit -> NaN (the steps holding them are left out)
    action = s.action
    ok = _finite_within(action[:, 1:], lim.max_abs_action)
    if not ok.all():
        k = int(np.argmin(ok))
        if not skip:
            fail(topics.action.topic, action[k, 0], "action value out of range: " + _first_bad_value(
                action[k, 1:], ("steer", "speed"), lim.max_abs_action) + " (checks.max_abs_action)")
        out.bad_actions = int((~ok).sum())
        action = action.copy()
        action[~ok, 1:] = np.nan
    # IMU: dropped
    imu = s.imu
    if imu.shape[1] > 1:
        ok = _finite_within(imu[:, 1:], lim.max_abs_imu)
        if not ok.all():
            k = int(np.argmin(ok))
            if not skip:
                fail(topics.imu.topic, imu[k, 0], "IMU value out of range: " + _first_bad_value(
                    imu[k, 1:], s.imu_fields, lim.max_abs_imu) + " (checks.max_abs_imu)")
            out.bad_imu = int((~ok).sum())
            imu = imu[ok]
    if len(pose) == 0:
        raise BagError(bag, f"no finite pose among {len(s.pose)} pose messages", topic=topics.pose.topic)
    return replace(s, pose=pose, action=action, imu=imu), out
