"""Evaluation figures (matplotlib, Agg backend, PNG).

* :func:`distribution_figure`: histograms of lane centeredness alpha, road angle beta, speed
  and the two actions, one row per run (the appendix's Figs. 16-19). The bins of a column are
  shared by all rows so the rows compare directly.
* :func:`trajectory_figure`: the driven path seen from above over the road's lane edges
  (from the road's centre waypoints at +-H), coloured by |alpha|; the start and an emergency
  stop are marked.
* :func:`plot_evaluation`: every figure of an evaluation folder, from its CSV files.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from .figures import outside_legend, save  # noqa: E402

__all__ = ["DIST_COLUMNS", "distribution_figure", "trajectory_figure", "road_geometry",
           "plot_evaluation"]

#: (trace column, axis label) of the distribution figure's columns.
DIST_COLUMNS = (
    ("alpha", "lane centeredness α"),
    ("beta", "road angle β (rad)"),
    ("speed", "speed v (m/s)"),
    ("steer", "steering action (rad)"),
    ("target_speed", "target speed action (m/s)"),
)


def _bins(values: list[np.ndarray], n: int = 40) -> np.ndarray:
    allv = np.concatenate([np.asarray(v, np.float64) for v in values]) if values else np.zeros(1)
    lo, hi = float(np.min(allv)), float(np.max(allv))
    if hi - lo < 1e-6:
        lo, hi = lo - 0.05, hi + 0.05
    return np.linspace(lo, hi, n + 1)


def distribution_figure(traces: list[tuple[str, dict]], path, title: str = "") -> Path:
    """Histograms (probability density) of alpha, beta, speed and actions; one row per
    (label, trace), the quantity (with its unit) above the first row and below the last."""
    if not traces:
        raise ValueError("distribution_figure: no runs to draw")
    n = len(traces)
    fig, axes = plt.subplots(n, len(DIST_COLUMNS), figsize=(3.0 * len(DIST_COLUMNS),
                                                            1.9 * n + 1.0), squeeze=False,
                             layout="constrained")
    for j, (col, label) in enumerate(DIST_COLUMNS):
        bins = _bins([tr[col] for _, tr in traces])
        if col == "alpha":
            bins = np.linspace(-1.0, 1.0, 41)
        for i, (name, tr) in enumerate(traces):
            ax = axes[i, j]
            ax.hist(tr[col], bins=bins, density=True, color=f"C{j}", alpha=0.85)
            ax.axvline(float(np.mean(tr[col])), color="k", lw=0.8, ls="--")
            if i == 0:
                ax.set_title(label, fontsize=9)
            if i == n - 1:
                ax.set_xlabel(label, fontsize=9)
            if j == 0:
                ax.set_ylabel(name, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.xaxis.set_major_locator(MaxNLocator(5))
    note = "histograms (probability density per unit of the quantity); dashed: the run's mean"
    return save(fig, path, f"{title}\n{note}" if title else note)


def road_geometry(road_name: str):
    """(centre (N, 2), left edge, right edge) of a Jackal road (m)."""
    from gvfrl.sim.worlds import load_world
    road = load_world("jackal", road_name).road
    H = road.half_width
    return road.points, road.offset_curve(H), road.offset_curve(-H)


def _closed(p: np.ndarray) -> np.ndarray:
    return np.vstack([p, p[:1]])


def trajectory_figure(trace: dict, road_name: str, path, title: str = "",
                      stopped: bool = False) -> Path:
    """Top-down view of the run over the road; the path coloured by |alpha| (0..1).

    The title is wrapped to the figure's width (a long one takes several lines), the
    legend sits below the map.
    """
    centre, left, right = road_geometry(road_name)
    fig, ax = plt.subplots(figsize=(6.5, 5.5), layout="constrained")
    for i, edge in enumerate((left, right)):
        e = _closed(edge)
        ax.plot(e[:, 0], e[:, 1], color="0.2", lw=1.2, label="lane edges" if i == 0 else None)
    c = _closed(centre)
    ax.plot(c[:, 0], c[:, 1], color="0.6", lw=0.8, ls="--", label="centre line")
    xy = np.stack([trace["x"], trace["y"]], 1)
    if len(xy) >= 2:
        segs = np.stack([xy[:-1], xy[1:]], 1)
        lc = LineCollection(segs, cmap="plasma", norm=plt.Normalize(0.0, 1.0), lw=2.0)
        lc.set_array(np.abs(np.asarray(trace["alpha"][1:], np.float64)))
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, label="|α| (lane centeredness, normalized)", shrink=0.8)
    ax.plot(xy[0, 0], xy[0, 1], "o", color="green", ms=7, ls="none", label="start")
    if stopped:
        ax.plot(xy[-1, 0], xy[-1, 1], "X", color="red", ms=10, ls="none",
                label="emergency stop")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    outside_legend(fig, [ax])
    return save(fig, path, title, fontsize=10)


def plot_evaluation(folder, rows: list[dict] | None = None, out_dir=None,
                    traces: dict | None = None, trajectories: bool = True) -> list[Path]:
    """Draw the distribution figures (one per road shape and direction) and trajectories.

    Args:
        folder: an evaluation folder (``summary.csv``, ``runs/``), or None with ``rows``
            and ``traces`` given.
        rows: summary rows (default: read ``folder/summary.csv``); each row may carry a
            ``_folder`` key naming the folder its trace lives in.
        out_dir: where the PNGs go (default ``folder``); trajectories go next to the traces.
        traces: {run name: trace} already in memory (default: read from the CSVs).
        trajectories: also draw one trajectory PNG per run.
    Returns the written paths.
    """
    from .outputs import RUNS_DIR, SUMMARY_FILE, read_summary_csv, read_trace_csv
    from .tables import order_rows, shape_name

    folder = None if folder is None else Path(folder)
    if rows is None:
        rows = read_summary_csv(folder / SUMMARY_FILE)
    out = Path(out_dir) if out_dir is not None else folder
    traces = dict(traces or {})

    def runs_dir(r) -> Path:
        return Path(r.get("_folder", folder)) / RUNS_DIR

    for r in rows:
        if r["run"] not in traces:
            traces[r["run"]] = read_trace_csv(runs_dir(r) / f"{r['run']}.csv")
    written = []
    groups: dict[tuple, list[dict]] = {}
    for r in order_rows(rows):
        groups.setdefault((r["base_road"], r["direction"]), []).append(r)
    for (road, direction), grp in groups.items():
        items = [(f"{r['experiment']}\n{r['road']}", traces[r["run"]]) for r in grp]
        written.append(distribution_figure(
            items, out / f"distributions_{road}_{direction}.png",
            title=f"{shape_name(road)}, {direction.upper()}"))
    if trajectories:
        for r in rows:
            t = r.get("stop_time_s")
            title = (f"{r['experiment']} on {r['road']}: reward/s {r['reward_per_s']:.3f}, "
                     f"|α| {r['avg_abs_alpha']:.3f}"
                     + (f", emergency stop at {t:.1f} s" if r.get("left_lane") else ""))
            written.append(trajectory_figure(traces[r["run"]], r["road"],
                                             runs_dir(r) / f"{r['run']}_trajectory.png",
                                             title, stopped=bool(r.get("left_lane"))))
    return written
