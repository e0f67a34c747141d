"""Road assignment and the labels alpha, beta (appendix eq. 13-14) from centre waypoints.

A bag's road comes from the ``roads`` config: a list of :class:`~gvfrl.bags.config.RoadSpec`
whose ``pattern`` globs are matched against the bag's name (first match wins), each naming a
waypoint file (CSV ``x,y`` lines or YAML). The collector writes such a list to
``<bags>/roads.yaml``. The waypoints are in the order the expert drove them; with
``direction: auto`` the driving direction of a bag is the one the robot's heading agrees with
on average (so CW and CCW bags share one waypoint file).

Labels use :class:`gvfrl.sim.road.Road`: a global nearest-waypoint search, or for a road that
crosses itself the sliding window of eq. 14 (w waypoints around the previous step's index,
restarted with a global search at each segment's first step).
"""

from __future__ import annotations

import fnmatch
from pathlib import Path

import numpy as np
import yaml

from gvfrl.sim.road import Road, wrap_angle

from .config import RoadSpec

__all__ = [
    "load_waypoints",
    "save_waypoints",
    "load_roads_file",
    "save_roads_file",
    "match_road",
    "road_from_spec",
    "driving_direction",
    "initial_index",
    "label_poses",
    "project_poses",
    "beta_ahead",
]


def load_waypoints(path) -> np.ndarray:
    """(N, 2) waypoints (m) from a CSV (``x,y`` per line, ``#`` comments, optional header) or
    YAML (a list of [x, y] pairs, or a mapping with ``points``) file."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"waypoint file {p} does not exist")
    if p.suffix.lower() in (".yaml", ".yml"):
        data = yaml.safe_load(p.read_text())
        if isinstance(data, dict):
            data = data.get("points")
        pts = np.asarray(data, dtype=np.float64)
    else:
        rows = []
        for n, line in enumerate(p.read_text().splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = [v for v in line.replace(";", ",").replace("\t", ",").split(",") if v.strip()]
            try:
                rows.append([float(parts[0]), float(parts[1])])
            except (ValueError, IndexError):
                if not rows and n == 1:
                    continue  # header line
                raise ValueError(f"waypoint file {p}, line {n}: expected 'x,y', got {line!r}") from None
        pts = np.asarray(rows, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise ValueError(f"waypoint file {p}: need >= 3 (x, y) points, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"waypoint file {p}: non-finite values")
    return pts


def save_waypoints(path, points) -> None:
    """Write (N, 2) waypoints (m) as CSV ``x,y`` lines with a header."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = ["x,y"] + [f"{x:.6f},{y:.6f}" for x, y in np.asarray(points)]
    p.write_text("\n".join(lines) + "\n")


def load_roads_file(path) -> list[RoadSpec]:
    """The ``roads:`` list of a YAML file as RoadSpecs, waypoint paths resolved against its folder."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"roads file {p} does not exist")
    data = yaml.safe_load(p.read_text()) or {}
    items = data.get("roads") if isinstance(data, dict) else data
    if not isinstance(items, list):
        raise ValueError(f"roads file {p}: expected a 'roads:' list")
    out = []
    known = set(RoadSpec.__dataclass_fields__)
    for i, item in enumerate(items):
        bad = set(item) - known
        if bad:
            raise ValueError(f"roads file {p}, roads[{i}]: unknown keys {sorted(bad)}")
        spec = RoadSpec(**item)
        if not spec.waypoints:
            raise ValueError(f"roads file {p}, roads[{i}]: 'waypoints' is required")
        wp = Path(spec.waypoints)
        if not wp.is_absolute():
            spec.waypoints = str(p.parent / wp)
        out.append(spec)
    return out


def save_roads_file(path, specs: list[RoadSpec]) -> None:
    """Write RoadSpecs as a ``roads:`` YAML list (paths as given)."""
    items = [{k: getattr(s, k) for k in RoadSpec.__dataclass_fields__} for s in specs]
    Path(path).write_text(yaml.safe_dump({"roads": items}, sort_keys=False))


def match_road(name: str, specs: list[RoadSpec]) -> RoadSpec:
    """The first spec whose glob matches the bag name; KeyError if none."""
    for s in specs:
        if fnmatch.fnmatch(name, s.pattern):
            return s
    raise KeyError(f"no road pattern matches bag {name!r} (patterns: {[s.pattern for s in specs]})")


def road_from_spec(spec: RoadSpec) -> Road:
    """The :class:`Road` of a spec in waypoint-file order."""
    pts = load_waypoints(spec.waypoints)
    return Road(pts, half_width=spec.half_width, name=spec.name or Path(spec.waypoints).stem, crossing=spec.crossing)


def _candidates(road: Road, xy, k: int = 8):
    """Indices (M, k) of the k nearest waypoints of each position."""
    k = min(k, len(road))
    return road._tree.query(xy, k=k)[1].reshape(len(xy), k)


def driving_direction(road: Road, x, y, yaw, k: int = 8) -> str:
    """``forward`` if the robot's heading agrees with the waypoint order on average, else ``reverse``.

    Per pose, of the ``k`` nearest waypoints the one whose road heading is most nearly
    parallel (either way) to the yaw votes with the sign of that cosine; near a figure-8's
    crossing this picks the branch being driven rather than the other one.
    """
    xy = np.stack([np.asarray(x, float), np.asarray(y, float)], 1)
    cand = _candidates(road, xy, k)
    c = np.cos(road.heading[cand] - np.asarray(yaw, float)[:, None])
    best = c[np.arange(len(xy)), np.abs(c).argmax(1)]
    return "forward" if float(np.sum(best)) >= 0 else "reverse"


def initial_index(road: Road, xy, yaw: float, k: int = 8) -> int:
    """Eq. 14's first step for a crossing road: the nearest of the ``k`` nearest waypoints whose
    road heading is within 60 degrees of ``yaw`` (so a start on the crossing takes the branch
    being driven); the best-aligned one if none is."""
    cand = _candidates(road, np.asarray(xy, float).reshape(1, 2), k)[0]  # nearest first
    c = np.cos(road.heading[cand] - yaw)
    ok = np.nonzero(c > 0.5)[0]  # heading within 60 degrees of the yaw
    return int(cand[ok[0]] if len(ok) else cand[np.argmax(c)])


def project_poses(road: Road, x, y, yaw, segment, window: int = 10):
    """alpha, beta (eq. 13), the nearest waypoint index and the projection's arc length s (m)
    at each pose: the search of :func:`label_poses`."""
    xy = np.stack([np.asarray(x, float), np.asarray(y, float)], 1)
    yaw = np.asarray(yaw, float)
    if not road.crossing:
        q = road.query(xy, yaw)
        return q.alpha.astype(np.float32), q.beta.astype(np.float32), q.index, q.s
    alpha = np.empty(len(xy), np.float32)
    beta = np.empty(len(xy), np.float32)
    index = np.empty(len(xy), np.int64)
    s = np.empty(len(xy), np.float64)
    prev = None
    for t in range(len(xy)):
        if t == 0 or segment[t] != segment[t - 1]:
            prev = initial_index(road, xy[t], yaw[t])
        q = road.query(xy[t:t + 1], yaw[t:t + 1], prev_index=prev, window=window)
        alpha[t], beta[t], index[t], s[t] = q.alpha[0], q.beta[0], q.index[0], q.s[0]
        prev = int(q.index[0])
    return alpha, beta, index, s


def label_poses(road: Road, x, y, yaw, segment, window: int = 10):
    """alpha, beta (eq. 13) and the nearest waypoint index at each pose.

    ``road`` must already be in the driving direction. For ``road.crossing`` the search is
    sequential with the eq. 14 window around the previous step's index, restarting with a
    global search at each new ``segment`` value: the nearest waypoint of the 8 nearest whose
    heading agrees with the yaw (:func:`initial_index`; a choice, the appendix takes the plain
    nearest one, ambiguous when a segment starts on the crossing).
    """
    alpha, beta, index, _ = project_poses(road, x, y, yaw, segment, window)
    return alpha, beta, index


def beta_ahead(road: Road, s, yaw, ahead_m: float) -> np.ndarray:
    """The road angle ``ahead_m`` metres ahead: ``clip(wrap(heading(s + ahead_m) - yaw),
    -pi/2, pi/2)`` (rad), with ``s`` the projection's arc length (m, :func:`project_poses`) and
    the heading interpolated as at a projection (:meth:`Road.heading_at`). ``ahead_m = 0`` is
    beta. Not in the appendix: the label the camera sees, which at 0.36 m and more ahead of
    the base does not show the road under the robot (docs/bags.md, "Extra labels")."""
    if not np.isfinite(ahead_m) or ahead_m < 0:
        raise ValueError(f"beta_ahead: ahead_m must be a finite distance >= 0 m, got {ahead_m}")
    angle = wrap_angle(road.heading_at(np.asarray(s, np.float64) + float(ahead_m)) - np.asarray(yaw, np.float64))
    return np.clip(angle, -np.pi / 2, np.pi / 2).astype(np.float32)
