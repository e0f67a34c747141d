"""The expert's centre waypoints: recorded while driving near the centre, then cleaned.

The appendix: an expert drove the Jackal "in the approximate center of lane"; LIDAR
localization "produced poses periodically to form the center waypoints; these were cleaned up
by removing overlapping waypoints to form a closed loop path". :func:`record_expert_waypoints`
simulates that recording (slowly varying off-centre offset, irregular spacing, localization
jitter, a recording that runs past its start); :func:`clean_waypoints` is the clean-up, usable
on real recordings too.
"""

from __future__ import annotations

import numpy as np

from gvfrl.sim.road import Road

from .config import ExpertConfig

__all__ = ["record_expert_waypoints", "clean_waypoints", "expert_waypoints"]


def _smooth_offset(s, length: float, std: float, rng, n_waves: int = 4):
    """A smooth random lateral offset (m) along the arc length s (m), std ``std``."""
    if std <= 0:
        return np.zeros_like(s)
    k = rng.integers(1, 6, size=n_waves)
    ph = rng.uniform(0, 2 * np.pi, size=n_waves)
    amp = rng.normal(0, 1, size=n_waves)
    w = (amp[None, :] * np.sin(2 * np.pi * k[None, :] * s[:, None] / length + ph[None, :])).sum(1)
    return std * w / max(np.sqrt(0.5 * (amp ** 2).sum()), 1e-9)


def record_expert_waypoints(road: Road, cfg: ExpertConfig, rng: np.random.Generator, localize=None) -> np.ndarray:
    """The raw recording (M, 2) (m) of an expert driving ``road`` once in its point order and
    ``cfg.overlap`` of a lap further, as localization saw it: ``localize(points) -> points``
    adds the localization's repeatable error (None: none), then ``noise_std`` jitter."""
    total = road.length * (1.0 + cfg.overlap)
    steps = rng.uniform(cfg.spacing_min, cfg.spacing_max, size=int(total / cfg.spacing_min) + 2)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    s = s[s < total]
    off = _smooth_offset(s, road.length, cfg.offset_std, rng)
    pts = np.empty((len(s), 2))
    for i, si in enumerate(s):
        p, h = road.point_at(si)
        pts[i] = p + off[i] * np.array([-np.sin(h), np.cos(h)])
    if localize is not None:
        pts = localize(pts)
    return pts + rng.normal(0.0, cfg.noise_std, size=pts.shape)


def clean_waypoints(points, min_spacing: float = 0.025) -> np.ndarray:
    """Close a recorded loop and thin it.

    1. Overlap removal: once the recording has gone farther from its first point than a
       quarter of its extent, the lap ends at the first return near the first point (within
       ``max(0.1 m, 5 x median spacing)``) *heading the same way* (so a figure-8's crossing is
       not taken for the start), at the point closest to the first one; everything after it
       (the overlap) is dropped.
    2. Waypoints closer than ``min_spacing`` (m) to the previous kept one are dropped, and so
       is a last waypoint within ``min_spacing`` of the first.
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 4:
        raise ValueError(f"clean_waypoints: need >= 4 points, got {len(p)}")
    d0 = np.linalg.norm(p - p[0], axis=1)
    extent = np.ptp(p, axis=0).max()
    far = np.nonzero(d0 > 0.25 * extent)[0]
    if len(far):
        step = np.diff(p, axis=0)
        heading = np.arctan2(step[:, 1], step[:, 0])
        heading = np.append(heading, heading[-1])
        close_r = max(0.1, 5.0 * float(np.median(np.linalg.norm(step, axis=1))))
        idx = np.arange(len(p))
        cand = (idx > far[0]) & (d0 < close_r) & (np.cos(heading - heading[0]) > 0.7)
        if cand.any():
            a = int(np.argmax(cand))
            b = a
            while b + 1 < len(p) and cand[b + 1]:
                b += 1
            end = a + int(np.argmin(d0[a:b + 1]))
            p = p[:end + 1] if d0[end] >= min_spacing else p[:end]
    keep = [0]
    for i in range(1, len(p)):
        if np.linalg.norm(p[i] - p[keep[-1]]) >= min_spacing:
            keep.append(i)
    out = p[keep]
    while len(out) > 3 and np.linalg.norm(out[-1] - out[0]) < min_spacing:
        out = out[:-1]
    return out


def expert_waypoints(road: Road, cfg: ExpertConfig, rng: np.random.Generator, localize=None) -> np.ndarray:
    """Recorded then cleaned expert centre waypoints (N, 2) (m) of ``road``, in its point order."""
    return clean_waypoints(record_expert_waypoints(road, cfg, rng, localize), cfg.min_spacing)
