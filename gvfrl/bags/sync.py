"""Resampling the streams of one bag onto a fixed grid (pure numpy, no I/O).

* Grid: ``t_k = t_0 + k / rate`` with ``t_0`` the first camera frame inside the
  localization/camera overlap, up to the overlap's end.
* Localization: linear interpolation of x, y and of the *unwrapped* yaw (so yaw is interpolated
  on the circle, the short way); a gap between two poses longer than ``max_pose_gap_s`` is
  not bridged: grid steps inside it are invalid and split the data into segments.
* Speed: ``|p_t - p_{t-1}| * rate`` (change of position over one step) inside each run of
  valid poses; the first step of a run uses the forward difference.
* Camera: the frame nearest each grid time, if within ``camera_tolerance_s``; otherwise the
  step is a *dropped frame* (no row; the segment splits there).
* Localization *breaks* (intervals the value checks of :mod:`gvfrl.bags.integrity` found bad:
  around a dropped non-finite pose, or a pose jump) are never bridged: the steps after the
  break's first pose up to and including the first step at or after its last pose are left
  out (even a break shorter than a grid step splits the segment).
* Action: the last command at or before the grid time (zero-order hold), if at most
  ``max_action_age_s`` old and finite (a command the value checks set to NaN is not held).
* Rows are the steps valid for all three; segments are runs of consecutive rows; segments
  shorter than ``min_segment_steps`` are discarded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import GridConfig

__all__ = [
    "SyncResult",
    "make_grid",
    "interpolate_poses",
    "speed_from_poses",
    "nearest_frames",
    "hold_actions",
    "runs",
    "synchronize",
]


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def make_grid(anchor: float, start: float, end: float, rate_hz: float, tol: float = 1e-9) -> np.ndarray:
    """Grid times ``anchor + k / rate_hz`` (s) lying in [start - tol, end + tol]."""
    dt = 1.0 / rate_hz
    k0 = int(np.ceil((start - tol - anchor) / dt))
    k1 = int(np.floor((end + tol - anchor) / dt))
    if k1 < k0:
        return np.zeros(0)
    return anchor + np.arange(k0, k1 + 1) * dt


def _dedupe(t, *cols):
    """Keep the last of samples with equal stamps."""
    keep = np.ones(len(t), bool)
    keep[:-1] = t[1:] > t[:-1]
    return (t[keep],) + tuple(c[keep] for c in cols)


def interpolate_poses(t, x, y, yaw, grid, max_gap: float, breaks=None):
    """Linear interpolation of poses (s, m, m, rad) at ``grid`` (s).

    Returns ``(x, y, yaw, valid, n_gaps)``: interpolated values (yaw wrapped to [-pi, pi)),
    the mask of grid steps inside the pose stream, not in a gap longer than ``max_gap`` and not
    cut by one of the ``breaks`` ((B, 2) [t_a, t_b], s: the steps after t_a up to and
    including the first one at or after t_b are invalid, so the data always splits there), and
    the number of gaps longer than ``max_gap`` overlapping the grid.
    """
    t, x, y, yaw = _dedupe(np.asarray(t, float), np.asarray(x, float), np.asarray(y, float), np.asarray(yaw, float))
    grid = np.asarray(grid, float)
    uyaw = np.unwrap(yaw)
    gx, gy, gyaw = (np.interp(grid, t, v) for v in (x, y, uyaw))
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, max(len(t) - 2, 0))
    inside = (grid >= t[0] - 1e-12) & (grid <= t[-1] + 1e-12)
    if len(t) >= 2:
        gap = t[i + 1] - t[i]
        on_sample = np.isclose(grid, t[i], atol=1e-9, rtol=0) | np.isclose(grid, t[i + 1], atol=1e-9, rtol=0)
        valid = inside & ((gap <= max_gap + 1e-9) | on_sample)
        big = np.nonzero(np.diff(t) > max_gap + 1e-9)[0]
        n_gaps = int(np.sum((t[big + 1] > grid[0]) & (t[big] < grid[-1]))) if len(grid) else 0
    else:
        valid = inside
        n_gaps = 0
    if breaks is not None and len(breaks) and len(grid):
        b = np.asarray(breaks, float)
        lo = np.searchsorted(grid, b[:, 0] + 1e-9, side="left")  # first step after t_a
        hi = np.searchsorted(grid, b[:, 1] - 1e-9, side="left")  # first step at or after t_b
        mark = np.zeros(len(grid) + 1, np.int64)
        np.add.at(mark, lo, 1)
        np.add.at(mark, np.minimum(hi + 1, len(grid)), -1)
        valid = valid & (np.cumsum(mark)[:-1] == 0)
    return gx, gy, _wrap(gyaw), valid, n_gaps


def runs(mask) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the runs of True in ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist()))


def speed_from_poses(x, y, valid, rate_hz: float) -> np.ndarray:
    """Speed (m/s) = change of position over one grid step, inside each run of valid poses.

    Backward difference ``|p_t - p_{t-1}| * rate``; a run's first step takes the forward
    difference; a run of one step has speed 0; invalid steps are NaN.
    """
    v = np.full(len(x), np.nan)
    step = np.hypot(np.diff(x), np.diff(y)) * rate_hz
    for a, b in runs(valid):
        if b - a == 1:
            v[a] = 0.0
            continue
        v[a + 1:b] = step[a:b - 1]
        v[a] = step[a]
    return v


def nearest_frames(t_cam, grid, tol: float) -> np.ndarray:
    """Index of the camera frame nearest each grid time, -1 where none is within ``tol`` (s)."""
    t_cam = np.asarray(t_cam, float)
    j = np.clip(np.searchsorted(t_cam, grid), 1, max(len(t_cam) - 1, 1))
    if len(t_cam) == 1:
        j = np.zeros(len(grid), int)
        best = j
    else:
        left, right = j - 1, j
        best = np.where(np.abs(t_cam[left] - grid) <= np.abs(t_cam[right] - grid), left, right)
    ok = np.abs(t_cam[best] - grid) <= tol + 1e-9
    return np.where(ok, best, -1)


def hold_actions(t_act, values, grid, max_age: float):
    """Zero-order hold: the last command at or before each grid time.

    Returns ``(held (K, d), valid (K,))``; invalid where no command precedes the grid time,
    the last one is older than ``max_age`` (s) or not finite. Commands with equal stamps: the
    last one wins.
    """
    t_act, values = _dedupe(np.asarray(t_act, float), np.asarray(values, float))
    i = np.searchsorted(t_act, np.asarray(grid) + 1e-9, side="right") - 1
    valid = i >= 0
    ic = np.clip(i, 0, None)
    valid &= (np.asarray(grid) - t_act[ic]) <= max_age + 1e-9
    held = values[ic]
    valid &= np.isfinite(held).all(1)
    return held, valid


@dataclass
class SyncResult:
    """Synchronized rows of one bag.

    Arrays over rows (in time order): stamp (s since the bag's start), x, y, yaw (m, m, rad),
    speed (m/s), action (R, 2), last_action (R, 2), frame (camera frame index), done (last row
    of a segment), segment (segment number). Stats: grid_steps, gaps (pose gaps not bridged),
    dropped_frames, stale_action_steps, segments, short_segments (discarded).
    """

    stamp: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    action: np.ndarray
    last_action: np.ndarray
    frame: np.ndarray
    done: np.ndarray
    segment: np.ndarray
    grid_steps: int
    gaps: int
    dropped_frames: int
    stale_action_steps: int
    segments: int
    short_segments: int

    def __len__(self) -> int:
        return len(self.stamp)


class NoOverlap(ValueError):
    """Localization and camera streams do not overlap in time."""


def synchronize(camera_t, pose, action, cfg: GridConfig, pose_breaks=None) -> SyncResult:
    """Resample camera stamps (F,), poses (P, 4: t, x, y, yaw) and actions (A, 3: t, steer,
    speed) onto the grid (see the module docstring); ``pose_breaks``: (B, 2) pose intervals
    (s) not to bridge.

    Raises:
        NoOverlap: localization and camera do not overlap (message gives both time ranges).
    """
    camera_t = np.asarray(camera_t, float)
    pose = np.asarray(pose, float)
    action = np.asarray(action, float)
    tol = cfg.camera_tolerance_s
    start = max(pose[0, 0], camera_t[0] - tol)
    end = min(pose[-1, 0], camera_t[-1] + tol)
    inside = camera_t[(camera_t >= start - tol) & (camera_t <= end + tol)]
    if end < start or len(inside) == 0:
        raise NoOverlap(
            f"localization [{pose[0, 0]:.3f}, {pose[-1, 0]:.3f}] s and camera [{camera_t[0]:.3f}, "
            f"{camera_t[-1]:.3f}] s do not overlap"
        )
    grid = make_grid(inside[0], start, end, cfg.rate_hz)
    gx, gy, gyaw, pose_ok, n_gaps = interpolate_poses(pose[:, 0], pose[:, 1], pose[:, 2], pose[:, 3], grid,
                                                      cfg.max_pose_gap_s, pose_breaks)
    speed = speed_from_poses(gx, gy, pose_ok, cfg.rate_hz)
    frame = nearest_frames(camera_t, grid, tol)
    held, act_ok = hold_actions(action[:, 0], action[:, 1:3], grid, cfg.max_action_age_s)
    cam_ok = frame >= 0
    rows = pose_ok & cam_ok & act_ok
    keep = np.zeros(len(grid), bool)
    seg_id = np.full(len(grid), -1)
    done = np.zeros(len(grid), bool)
    last = held.copy()
    n_seg = n_short = 0
    for a, b in runs(rows):
        if b - a < cfg.min_segment_steps:
            n_short += 1
            continue
        keep[a:b] = True
        seg_id[a:b] = n_seg
        done[b - 1] = True
        last[a + 1:b] = held[a:b - 1]
        last[a] = held[a]
        n_seg += 1
    return SyncResult(
        stamp=grid[keep], x=gx[keep], y=gy[keep], yaw=gyaw[keep], speed=speed[keep],
        action=held[keep], last_action=last[keep], frame=frame[keep], done=done[keep],
        segment=seg_id[keep], grid_steps=len(grid), gaps=n_gaps,
        dropped_frames=int(np.sum(pose_ok & ~cam_ok)), stale_action_steps=int(np.sum(pose_ok & cam_ok & ~act_ok)),
        segments=n_seg, short_segments=n_short,
    )
