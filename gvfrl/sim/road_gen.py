"""Generated training roads: rectilinear loops whose corners turn both ways (issue 26).

The paper's six training roads have few corners that turn against the loop (a right turn on a
counter-clockwise loop): 2.4% of the training rows, against 6-11% on the validation roads
lshape and stairs, where GVF-BCQ loses the lane (docs/results_readable.md, section 8). The
flip cannot add them (a mirrored turn against the loop still turns against the mirrored loop).
A *skyline* loop can: a ``width`` x ``height`` rectangle (m) whose bottom and top edges are cut
into columns of random width, each column raised (bottom) or lowered (top) by a random depth
with probability ``notch_prob``. Every change of height between neighbouring columns makes two
corners, one turning with the loop and one against it.

A loop is kept only if its centreline stays ``min_gap`` (m) away from every stretch of itself
more than ``2 * min_gap`` away along the road (so two lanes never touch: lane width 0.76 m), and
if at least ``min_notches`` columns are notched; otherwise the generator draws again (the same
seed always gives the same road).

    python -m gvfrl.sim.road_gen --seed 0 --name skyline0          # writes envs/jackal/skyline0.yaml

The files declare ``split: train_extra``: training roads beyond the paper's six, collected on
only when named (``python -m gvfrl.collect roads=[...,skyline0]``), never a default.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .road import polygon_centerline

__all__ = ["SkylineConfig", "skyline_points", "generate_skyline", "min_clearance", "corner_turns",
           "write_road_file"]


@dataclass(frozen=True)
class SkylineConfig:
    """Ranges the generator draws from (m unless stated)."""
    width: tuple = (4.6, 5.6)          # x extent of the loop
    height: tuple = (3.0, 3.4)         # y extent
    columns: tuple = (3, 5)            # columns per edge (inclusive range)
    min_column: float = 1.0            # narrowest column: a notch the lane can turn into
    depth: tuple = (0.8, 1.3)          # how far a notched column is raised / lowered
    notch_prob: float = 0.5
    min_notches: int = 2               # notched columns over both edges
    corner_radius: tuple = (0.3, 0.4)
    lane_width: float = 0.76
    min_gap: float = 1.0               # centreline clearance between non-neighbouring stretches
    spacing: float = 0.01              # centreline sampling for the checks (the jackal world's)


def _columns(rng, width: float, k: int, min_column: float) -> np.ndarray:
    """k + 1 boundaries from 0 to ``width``, every column at least ``min_column`` wide."""
    free = width - k * min_column
    w = min_column + free * rng.dirichlet(np.ones(k))
    return np.concatenate([[0.0], np.cumsum(w)])


def skyline_points(xb, bottom, xt, top) -> np.ndarray:
    """The counter-clockwise polygon of a skyline loop: bottom edge left to right at heights
    ``bottom[i]`` over ``[xb[i], xb[i+1]]``, top edge right to left at ``top[i]`` over
    ``[xt[i], xt[i+1]]``; collinear and repeated vertices removed."""
    pts = []
    for i in range(len(bottom)):
        pts += [(xb[i], bottom[i]), (xb[i + 1], bottom[i])]
    for i in reversed(range(len(top))):
        pts += [(xt[i + 1], top[i]), (xt[i], top[i])]
    pts = np.asarray(pts, dtype=np.float64)
    keep = []
    n = len(pts)
    for i in range(n):
        a, p, b = pts[i - 1], pts[i], pts[(i + 1) % n]
        if np.allclose(p, a):
            continue
        cross = (p[0] - a[0]) * (b[1] - p[1]) - (p[1] - a[1]) * (b[0] - p[0])
        if abs(cross) < 1e-12:
            continue
        keep.append(p)
    return np.asarray(keep)


def min_clearance(centerline: np.ndarray, spacing: float, min_arc: float) -> float:
    """The smallest distance (m) between two centreline points more than ``min_arc`` (m) apart
    along the closed road, both ways round."""
    n = len(centerline)
    d = np.linalg.norm(centerline[:, None, :] - centerline[None, :, :], axis=-1)
    i = np.arange(n)
    sep = np.abs(i[:, None] - i[None, :])
    sep = np.minimum(sep, n - sep) * spacing
    far = sep > min_arc
    return float(d[far].min()) if far.any() else math.inf


def corner_turns(points: np.ndarray) -> np.ndarray:
    """The signed turn (rad, + = left) at each vertex of a closed polygon."""
    d_in = points - np.roll(points, 1, axis=0)
    d_out = np.roll(points, -1, axis=0) - points
    cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    dot = (d_in * d_out).sum(axis=1)
    return np.arctan2(cross, dot)


def generate_skyline(seed: int, cfg: SkylineConfig = SkylineConfig(), max_tries: int = 1000):
    """(control points (m, centred on the origin, counter-clockwise), corner radius (m)) of the
    skyline loop of ``seed``; raises RuntimeError if ``max_tries`` draws all fail the checks."""
    rng = np.random.default_rng(seed)
    for _ in range(max_tries):
        width, height = rng.uniform(*cfg.width), rng.uniform(*cfg.height)
        kb, kt = (int(rng.integers(cfg.columns[0], cfg.columns[1] + 1)) for _ in range(2))
        if min(kb, kt) * cfg.min_column > width:
            continue
        xb, xt = _columns(rng, width, kb, cfg.min_column), _columns(rng, width, kt, cfg.min_column)
        nb = rng.random(kb) < cfg.notch_prob
        nt = rng.random(kt) < cfg.notch_prob
        if nb.sum() + nt.sum() < cfg.min_notches or nb.all() or nt.all():
            continue
        bottom = np.where(nb, rng.uniform(*cfg.depth, kb), 0.0)
        top = np.where(nt, height - rng.uniform(*cfg.depth, kt), height)
        radius = float(rng.uniform(*cfg.corner_radius))
        cp = skyline_points(xb, bottom, xt, top) - np.array([width / 2, height / 2])
        # every straight between corners must hold both fillets
        seg = np.linalg.norm(np.roll(cp, -1, axis=0) - cp, axis=1)
        if seg.min() < 2 * radius + 0.2:
            continue
        line = polygon_centerline(cp, radius, cfg.spacing)
        if min_clearance(line, cfg.spacing, 2 * cfg.min_gap) < cfg.min_gap:
            continue
        return np.round(cp, 3), round(radius, 3)
    raise RuntimeError(f"road_gen: no skyline loop for seed {seed} passed the checks in "
                       f"{max_tries} draws (widen SkylineConfig's ranges)")


def write_road_file(path, name: str, seed: int, cfg: SkylineConfig = SkylineConfig(),
                    surface: str = "carpet_a") -> Path:
    """Write the world file of skyline ``seed`` as road ``name`` (split train_extra)."""
    cp, radius = generate_skyline(seed, cfg)
    turns = corner_turns(cp)
    n_with, n_against = int((turns > 0).sum()), int((turns < 0).sum())
    doc = {
        "name": name, "world": "jackal", "split": "train_extra", "shape": "polygon",
        "control_points": [[float(x), float(y)] for x, y in cp],
        "corner_radius": radius, "lane_width": cfg.lane_width, "surface": surface,
        "description": (f"Generated training road (python -m gvfrl.sim.road_gen --seed {seed} "
                        f"--name {name}): a skyline loop, {n_with} corners turning with the "
                        f"counter-clockwise loop and {n_against} against it."),
    }
    path = Path(path)
    path.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100))
    return path


def main(argv=None) -> None:
    from .worlds import ENVS_DIR, load_road_spec
    p = argparse.ArgumentParser(prog="python -m gvfrl.sim.road_gen", description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--name", required=True, help="road name (the file is <out>/<name>.yaml)")
    p.add_argument("--out", default=str(Path(ENVS_DIR) / "jackal"), help="folder (default: envs/jackal)")
    p.add_argument("--overwrite", action="store_true")
    a = p.parse_args(argv)
    path = Path(a.out) / f"{a.name}.yaml"
    if path.exists() and not a.overwrite:
        raise SystemExit(f"road_gen: {path} exists (pass --overwrite to replace it)")
    write_road_file(path, a.name, a.seed)
    spec = load_road_spec(path)          # the world loader's own checks (crossing, fields)
    print(f"road_gen: wrote {path}: {len(spec.control_points)} corners, radius {spec.corner_radius} m")


if __name__ == "__main__":
    main()
