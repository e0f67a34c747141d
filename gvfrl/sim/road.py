"""Closed-loop road geometry: centerlines, nearest-point queries, lane centeredness and road angle.

Conventions (see ``docs/conventions.md``): a :class:`Road` is traversed in the order of its
points (its *driving direction*). The signed lateral ``offset`` (m) is positive to the
**left** of the driving direction; ``road_heading`` (rad) is the tangent direction of travel.

* lane centeredness ``alpha = clip(offset / H, -1, 1)`` (H = half lane width, m),
* road angle ``beta = clip(wrap(road_heading - yaw), -pi/2, pi/2)``,

as in the appendix's eq. 13, with signs chosen so that mirroring world and pose negates both.
``alpha`` has the sign of TORCS's ``trackPos`` and ``beta`` that of TORCS's ``angle``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

__all__ = [
    "Road",
    "RoadQuery",
    "wrap_angle",
    "circle_centerline",
    "spline_centerline",
    "polygon_centerline",
    "resample_closed",
    "self_intersections",
]


def wrap_angle(a):
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


# ----------------------------------------------------------------------------------------------
# Centerline construction
# ----------------------------------------------------------------------------------------------
def resample_closed(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a closed polyline (first point not repeated) at equal arc-length ``spacing`` (m)."""
    pts = np.asarray(points, dtype=np.float64)
    loop = np.vstack([pts, pts[:1]])
    seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    n = max(int(round(total / spacing)), 8)
    t = np.linspace(0.0, total, n, endpoint=False)
    x = np.interp(t, s, loop[:, 0])
    y = np.interp(t, s, loop[:, 1])
    return np.stack([x, y], axis=1)


def circle_centerline(center, radius: float, spacing: float) -> np.ndarray:
    """Counter-clockwise circle of ``radius`` (m) about ``center`` sampled every ``spacing`` m."""
    n = max(int(round(2 * np.pi * radius / spacing)), 8)
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.stack([center[0] + radius * np.cos(th), center[1] + radius * np.sin(th)], axis=1)


def spline_centerline(control_points, spacing: float) -> np.ndarray:
    """Smooth periodic cubic spline through ``control_points`` (m), resampled by arc length."""
    cp = np.asarray(control_points, dtype=np.float64)
    loop = np.vstack([cp, cp[:1]])
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
    spl = CubicSpline(chord, loop, bc_type="periodic")
    dense = spl(np.linspace(0.0, chord[-1], max(50 * len(cp), 2000), endpoint=False))
    return resample_closed(dense, spacing)


def polygon_centerline(control_points, corner_radius: float, spacing: float) -> np.ndarray:
    """Straight segments between ``control_points`` with sharp (radius 0) or rounded corners.

    A rounded corner is a circular fillet of ``corner_radius`` (m) tangent to both segments.
    """
    cp = np.asarray(control_points, dtype=np.float64)
    n = len(cp)
    if corner_radius <= 0.0:
        return resample_closed(cp, spacing)
    out = []
    for i in range(n):
        p_prev, p, p_next = cp[i - 1], cp[i], cp[(i + 1) % n]
        d_in = (p - p_prev) / np.linalg.norm(p - p_prev)
        d_out = (p_next - p) / np.linalg.norm(p_next - p)
        turn = math.atan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], float(d_in @ d_out))
        if abs(turn) < 1e-9:
            out.append(p)
            continue
        cut = corner_radius * math.tan(abs(turn) / 2.0)
        max_cut = 0.5 * min(np.linalg.norm(p - p_prev), np.linalg.norm(p_next - p))
        r = corner_radius if cut <= max_cut else max_cut / math.tan(abs(turn) / 2.0)
        cut = min(cut, max_cut)
        start = p - d_in * cut
        normal = np.array([-d_in[1], d_in[0]]) * math.copysign(1.0, turn)
        center = start + normal * r
        a0 = math.atan2(start[1] - center[1], start[0] - center[0])
        k = max(int(abs(turn) * r / (spacing * 0.5)), 4)
        for a in np.linspace(a0, a0 + turn, k + 1):
            out.append(center + r * np.array([math.cos(a), math.sin(a)]))
    return resample_closed(np.asarray(out), spacing)


def self_intersections(points: np.ndarray, stride: int = 1) -> int:
    """Number of crossings between non-adjacent segments of the closed polyline ``points``."""
    p = np.asarray(points, dtype=np.float64)[::stride]
    a, b = p, np.roll(p, -1, axis=0)
    n = len(p)
    d = b - a

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    ai, di = a[:, None, :], d[:, None, :]
    aj, dj = a[None, :, :], d[None, :, :]
    denom = cross(di, dj)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(aj - ai, dj) / denom
        u = cross(aj - ai, di) / denom
    hit = (np.abs(denom) > 1e-12) & (t > 0) & (t < 1) & (u > 0) & (u < 1)
    idx = np.arange(n)
    gap = np.abs(idx[:, None] - idx[None, :])
    gap = np.minimum(gap, n - gap)
    hit &= gap > 1
    return int(np.triu(hit, 1).sum())


# ----------------------------------------------------------------------------------------------
# Queries
# ----------------------------------------------------------------------------------------------
@dataclass
class RoadQuery:
    """Result of :meth:`Road.query` (arrays over the queried poses).

    index: nearest waypoint index; offset: signed lateral offset (m, + left);
    road_heading: road direction at the projection (rad); alpha, beta: eq. 13 (unitless, rad);
    s: arc length of the projection along the road (m);
    track_pos: TORCS's ``trackPos`` = offset / H, unclipped (|track_pos| > 1 is off the lane);
    angle: TORCS's ``angle`` = road heading minus yaw, wrapped to [-pi, pi) (rad).
    """

    index: np.ndarray
    offset: np.ndarray
    road_heading: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    s: np.ndarray
    track_pos: np.ndarray
    angle: np.ndarray


class Road:
    """A closed road: centerline waypoints (m) in driving order and half lane width ``H`` (m).

    Args:
        points: (N, 2) centerline, first point not repeated.
        half_width: H, half of the lane width (m).
        name: road name.
        crossing: the centerline crosses itself (figure-8); queries then need a window search.
    """

    def __init__(self, points, half_width: float, name: str = "road", crossing: bool = False):
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ValueError(f"road {name!r}: points must be (N>=3, 2), got {pts.shape}")
        if half_width <= 0:
            raise ValueError(f"road {name!r}: half_width must be > 0, got {half_width}")
        self.points = pts
        self.half_width = float(half_width)
        self.name = name
        self.crossing = bool(crossing)
        seg = np.roll(pts, -1, axis=0) - pts
        self._seg = seg
        self._seg_len = np.linalg.norm(seg, axis=1)
        self.heading = np.arctan2(seg[:, 1], seg[:, 0])
        # tangent direction at each vertex (mean of the adjacent segments' headings); the road
        # heading at a projection interpolates between the two vertex tangents of its segment
        prev_h = np.roll(self.heading, 1)
        self._vertex_heading = prev_h + 0.5 * wrap_angle(self.heading - prev_h)
        self._vertex_dh = wrap_angle(np.roll(self._vertex_heading, -1) - self._vertex_heading)
        self.s = np.concatenate([[0.0], np.cumsum(self._seg_len)[:-1]])
        self.length = float(self._seg_len.sum())
        self.spacing = self.length / len(pts)
        self._tree = cKDTree(pts)

    # -- transforms ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.points)

    def reversed(self) -> "Road":
        """The same road driven in the opposite direction (CW <-> CCW)."""
        return Road(self.points[::-1].copy(), self.half_width, self.name, self.crossing)

    def mirrored(self) -> "Road":
        """Mirror image about the x axis (y -> -y), same point order."""
        return Road(self.points * np.array([1.0, -1.0]), self.half_width, self.name, self.crossing)

    # -- queries -------------------------------------------------------------------------------
    def nearest_index(self, xy, prev_index=None, window: int | None = None) -> np.ndarray:
        """Nearest waypoint index for each position ``xy`` (M, 2).

        Global KD-tree search, or, with ``prev_index`` and ``window`` given, the search is
        restricted to waypoints ``prev_index - window .. prev_index + window`` (wrapping), the
        appendix's eq. 14 for roads that cross themselves.
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        if prev_index is None or window is None:
            return self._tree.query(xy)[1].astype(np.int64)
        prev = np.broadcast_to(np.asarray(prev_index, dtype=np.int64), (len(xy),))
        cand = (prev[:, None] + np.arange(-window, window + 1)[None, :]) % len(self.points)
        d2 = ((self.points[cand] - xy[:, None, :]) ** 2).sum(-1)
        return cand[np.arange(len(xy)), d2.argmin(1)]

    def query(self, xy, yaw, prev_index=None, window: int | None = None) -> RoadQuery:
        """Project poses onto the centerline and compute offset, heading, alpha and beta.

        Args:
            xy: (M, 2) positions (m); yaw: (M,) vehicle yaw (rad).
            prev_index, window: see :meth:`nearest_index`.
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (len(xy),))
        i = self.nearest_index(xy, prev_index, window)
        n = len(self.points)
        # project onto the two segments adjacent to the nearest waypoint, keep the closer
        best = None
        for j in ((i - 1) % n, i):
            a = self.points[j]
            d = self._seg[j]
            L2 = self._seg_len[j] ** 2
            t = np.clip(((xy - a) * d).sum(1) / L2, 0.0, 1.0)
            proj = a + t[:, None] * d
            dist2 = ((xy - proj) ** 2).sum(1)
            cross = d[:, 0] * (xy[:, 1] - a[:, 1]) - d[:, 1] * (xy[:, 0] - a[:, 0])
            offset = np.sign(cross) * np.sqrt(dist2)
            s = self.s[j] + t * self._seg_len[j]
            heading = self._vertex_heading[j] + t * self._vertex_dh[j]
            cand = (dist2, offset, heading, s)
            if best is None:
                best = cand
            else:
                take = cand[0] < best[0]
                best = tuple(np.where(take, c, b) for c, b in zip(cand, best))
        _, offset, heading, s = best
        angle = wrap_angle(heading - yaw)
        return RoadQuery(
            index=i,
            offset=offset,
            road_heading=heading,
            alpha=np.clip(offset / self.half_width, -1.0, 1.0),
            beta=np.clip(angle, -np.pi / 2, np.pi / 2),
            s=s % self.length,
            track_pos=offset / self.half_width,
            angle=angle,
        )

    def heading_at(self, s) -> np.ndarray:
        """Road heading (rad) at arc lengths ``s`` (m, wraps), interpolated between the vertex
        tangents as :meth:`query` does at a projection (so ``heading_at(query(...).s)`` is its
        ``road_heading``)."""
        s = np.asarray(s, dtype=np.float64) % self.length
        j = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.points) - 1)
        t = np.clip((s - self.s[j]) / self._seg_len[j], 0.0, 1.0)
        return self._vertex_heading[j] + t * self._vertex_dh[j]

    def point_at(self, s: float) -> tuple[np.ndarray, float]:
        """Centerline position (m) and heading (rad) at arc length ``s`` (m, wraps)."""
        s = float(s) % self.length
        j = int(np.searchsorted(self.s, s, side="right") - 1)
        t = (s - self.s[j]) / self._seg_len[j]
        return self.points[j] + t * self._seg[j], float(self.heading[j])

    def offset_curve(self, offset: float) -> np.ndarray:
        """The closed curve at signed lateral ``offset`` (m, + left) from the centerline."""
        prev = np.roll(self._seg, 1, axis=0)
        tang = self._seg / self._seg_len[:, None] + prev / np.linalg.norm(prev, axis=1)[:, None]
        tang /= np.maximum(np.linalg.norm(tang, axis=1)[:, None], 1e-12)
        normal = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
        return self.points + offset * normal

    def curvature(self) -> np.ndarray:
        """Signed curvature (1/m, + left turn) at each waypoint."""
        dh = wrap_angle(self.heading - np.roll(self.heading, 1))
        return dh / self._seg_len


def window_nearest(points: np.ndarray, padded: np.ndarray, window: int, prev: int,
                   x: float, y: float) -> int:
    """Index of the waypoint nearest to (x, y) among ``prev - window .. prev + window``
    (wrapping) of a closed path ``points`` (N, 2).

    ``padded`` is :func:`wrap_pad` (points, window): the candidates are then one contiguous
    slice, with no index arithmetic per query. A window covering the whole path searches all.
    """
    n = len(points)
    if 2 * window + 1 >= n:
        d = points - (x, y)
        return int(np.einsum("ij,ij->i", d, d).argmin())
    prev %= n
    d = padded[prev:prev + 2 * window + 1] - (x, y)
    return (prev - window + int(np.einsum("ij,ij->i", d, d).argmin())) % n


def wrap_pad(points: np.ndarray, window: int) -> np.ndarray:
    """``points`` with ``window`` rows of wrap-around on each side (see window_nearest)."""
    window = min(window, len(points))
    return np.concatenate([points[len(points) - window:], points, points[:window]])


class _ScalarRoad:
    """A road's per-waypoint arrays as Python lists, for the scalar query (no numpy scalars)."""

    def __init__(self, road: Road, window: int):
        self.window = window
        self.padded = wrap_pad(road.points, window)
        self.px, self.py = road.points[:, 0].tolist(), road.points[:, 1].tolist()
        self.dx, self.dy = road._seg[:, 0].tolist(), road._seg[:, 1].tolist()
        self.L = road._seg_len.tolist()
        self.vh, self.vdh = road._vertex_heading.tolist(), road._vertex_dh.tolist()
        self.s = road.s.tolist()


def _query_one(road: Road, x: float, y: float, yaw: float, prev: int, window: int):
    """Scalar fast path of :meth:`Road.query` for one pose with a window search.

    Returns (index, offset m, road_heading rad, angle rad wrapped, s m).
    """
    fast = road.__dict__.get("_scalar")
    if fast is None or fast.window != window:
        fast = road._scalar = _ScalarRoad(road, window)
    n = len(fast.px)
    i = window_nearest(road.points, fast.padded, window, prev, x, y)
    best = None
    for j in ((i - 1) % n, i):
        ax, ay, dx, dy, L = fast.px[j], fast.py[j], fast.dx[j], fast.dy[j], fast.L[j]
        t = ((x - ax) * dx + (y - ay) * dy) / (L * L)
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        px, py = ax + t * dx, ay + t * dy
        dist2 = (x - px) ** 2 + (y - py) ** 2
        if best is None or dist2 < best[0]:
            cross = dx * (y - ay) - dy * (x - ax)
            off = math.copysign(math.sqrt(dist2), cross) if cross != 0 else 0.0
            hd = fast.vh[j] + t * fast.vdh[j]
            best = (dist2, off, hd, fast.s[j] + t * L)
    _, off, hd, s = best
    ang = (hd - yaw + math.pi) % (2 * math.pi) - math.pi
    return i, off, hd, ang, s % road.length
