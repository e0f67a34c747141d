"""Curves of the TORCS-like runs: mean +- std over seeds (Figs. 23-27) and lane traces (Fig. 28).

A *run directory* is what :func:`gvfrl.agents.ddpg.train` writes: ``run_info.json`` (name,
agent, seed), ``ddpg/scalars/<name>.csv`` (TorchRL CSVLogger, ``step,value`` rows; step =
environment frames), ``lane_traces.csv`` and ``summary.json`` once finished. A *multirun
directory* is any folder holding run directories at any depth (Hydra's
``multirun/<date>/<time>/<job>``).

Public functions (called by ``python -m gvfrl.plot``):

* :func:`plot_multirun` ``(multirun_dir, out_dir=None) -> list[Path]``;
* :func:`plot_lane_traces` ``(run_dir, out_dir=None) -> list[Path]``;
* :func:`load_runs` and :func:`aggregate` for tables.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

__all__ = ["find_runs", "load_runs", "aggregate", "plot_multirun", "plot_lane_traces", "final_table", "FIGURES"]

#: figure file stem -> (title, scalar name pattern; "{road}" expands to each test track)
FIGURES = {
    "fig23a_q_value": ("Critic Q-value (train batch)", "train_q_value"),
    "fig23b_gvf_td_error": ("GVF mean squared TD error", "train_td_error_mean"),
    "fig23c_behavior_loss": ("Behavior discriminator BCE", "train_loss_behavior"),
    "fig24_episode_length": ("Episode length on test tracks (steps)", "eval_episode_length_{road}"),
    "fig25_lane_centeredness": ("Mean |alpha| on test tracks", "eval_mean_abs_alpha_{road}"),
    "fig26_road_angle": ("Mean |beta| on test tracks (rad)", "eval_mean_abs_beta_{road}"),
    "fig27_speed_jerk": ("Std of change in target-speed command", "eval_speed_jerk_std_{road}"),
}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def find_runs(root) -> list[Path]:
    """Run directories (holding ``ddpg/scalars``) under ``root`` (``root`` itself included)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"find_runs: {root} is not a directory")
    return sorted({p.parent.parent for p in root.rglob("scalars") if p.parent.name == "ddpg" and p.is_dir()})


def _read_scalar(path: Path) -> tuple[np.ndarray, np.ndarray]:
    steps, values = [], []
    with open(path, newline="") as f:
        for row in csv.reader(f):
            if len(row) >= 2:
                steps.append(float(row[0]))
                values.append(float(row[1]))
    return np.asarray(steps), np.asarray(values)


def load_runs(root, finished_only: bool = False) -> dict[str, list[dict]]:
    """``{name: [run, ...]}``; a run is ``{"dir", "seed", "scalars": {name: (steps, values)}}``.

    ``finished_only`` skips runs without ``summary.json`` (still training or killed).
    """
    runs: dict[str, list[dict]] = defaultdict(list)
    for d in find_runs(root):
        if finished_only and not (d / "summary.json").exists():
            continue
        info_path = d / "run_info.json"
        info = json.loads(info_path.read_text()) if info_path.exists() else {"name": d.name, "seed": 0}
        scalars = {p.stem: _read_scalar(p) for p in sorted((d / "ddpg" / "scalars").glob("*.csv"))}
        runs[str(info.get("name", d.name))].append({"dir": d, "seed": info.get("seed", 0), "scalars": scalars})
    return dict(runs)


def aggregate(runs: list[dict], scalar: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """Mean and std over runs of ``scalar`` on the steps all of them logged.

    Returns ``(steps, mean, std, n_runs)`` or None when no run has the scalar.
    """
    series = [r["scalars"][scalar] for r in runs if scalar in r["scalars"] and len(r["scalars"][scalar][0])]
    if not series:
        return None
    common = series[0][0]
    for s, _ in series[1:]:
        common = np.intersect1d(common, s)
    if common.size == 0:
        return None
    stack = np.stack([v[np.searchsorted(s, common)] for s, v in ((np.asarray(s), np.asarray(v)) for s, v in series)])
    return common, stack.mean(0), stack.std(0), len(series)


def _roads(runs_by_name: dict) -> list[str]:
    roads = set()
    for runs in runs_by_name.values():
        for r in runs:
            roads |= {k[len("eval_episode_length_"):] for k in r["scalars"] if k.startswith("eval_episode_length_")}
    roads.discard("mean")
    return sorted(roads) + ["mean"]


def plot_multirun(multirun_dir, out_dir=None, finished_only: bool = False) -> list[Path]:
    """Mean +- std curves over seeds for every figure of :data:`FIGURES`; returns the files.

    Writes ``<out_dir>/<figure>.png`` (one panel per test track for the eval figures, plus
    their mean) and ``<out_dir>/final_table.md`` (last evaluation, mean +- std over seeds).
    ``out_dir`` defaults to ``multirun_dir``; ``finished_only`` ignores unfinished runs.
    """
    plt = _plt()
    runs_by_name = load_runs(multirun_dir, finished_only)
    if not runs_by_name:
        raise FileNotFoundError(f"plot_multirun: no run directory (ddpg/scalars) under {multirun_dir}")
    out = Path(out_dir) if out_dir is not None else Path(multirun_dir)
    out.mkdir(parents=True, exist_ok=True)
    roads = _roads(runs_by_name)
    written: list[Path] = []
    for stem, (title, pattern) in FIGURES.items():
        panels = [pattern.format(road=r) for r in roads] if "{road}" in pattern else [pattern]
        labels = roads if "{road}" in pattern else [""]
        ncol = min(len(panels), 4)
        nrow = (len(panels) + ncol - 1) // ncol
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.8 * nrow), squeeze=False)
        drawn = False
        for ax, scalar, label in zip(axes.flat, panels, labels):
            for name, runs in sorted(runs_by_name.items()):
                agg = aggregate(runs, scalar)
                if agg is None:
                    continue
                steps, mean, std, n = agg
                line, = ax.plot(steps, mean, label=f"{name} (n={n})", lw=1.2)
                ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.2)
                drawn = True
            ax.set_title(label or title, fontsize=9)
            ax.set_xlabel("env frames", fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[len(panels):]:
            ax.axis("off")
        if not drawn:
            plt.close(fig)
            continue
        axes.flat[0].legend(fontsize=6)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    table = out / "final_table.md"
    table.write_text(final_table(runs_by_name, roads))
    written.append(table)
    return written


def final_table(runs_by_name: dict, roads: list[str]) -> str:
    """Markdown table of the last evaluation per agent: mean +- std over seeds, all tracks' mean."""
    metrics = ["episode_length", "mean_abs_alpha", "mean_abs_beta", "speed_jerk_std", "return"]
    lines = ["| agent | seeds | frames | " + " | ".join(metrics) + " |", "|---" * (len(metrics) + 3) + "|"]
    for name, runs in sorted(runs_by_name.items()):
        cells = []
        frames = "-"
        for m in metrics:
            vals = [r["scalars"][f"eval_{m}_mean"][1][-1] for r in runs if f"eval_{m}_mean" in r["scalars"]]
            if m == "episode_length":
                fr = [r["scalars"][f"eval_{m}_mean"][0][-1] for r in runs if f"eval_{m}_mean" in r["scalars"]]
                frames = f"{int(np.mean(fr))}" if fr else "-"
            cells.append(f"{np.mean(vals):.3g} ± {np.std(vals):.2g}" if vals else "-")
        lines.append(f"| {name} | {len(runs)} | {frames} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _read_traces(path: Path) -> dict[str, np.ndarray]:
    traces: dict[str, list[float]] = defaultdict(list)
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            traces[row["road"]].append(float(row["alpha"]))
    return {k: np.asarray(v) for k, v in traces.items()}


def plot_lane_traces(run_dir, out_dir=None) -> list[Path]:
    """Fig. 28: lane centeredness alpha over the final evaluation episode on each test track.

    ``run_dir`` is one run (with ``lane_traces.csv``) or a multirun folder: then the first
    seed of every agent is overlaid. Writes ``<out_dir>/fig28_lane_traces.png`` (default
    ``out_dir`` = ``run_dir``) and returns ``[path]``.
    """
    plt = _plt()
    run_dir = Path(run_dir)
    if (run_dir / "lane_traces.csv").exists():
        info = run_dir / "run_info.json"
        name = json.loads(info.read_text())["name"] if info.exists() else run_dir.name
        sources = {name: run_dir / "lane_traces.csv"}
    else:
        sources = {}
        for name, runs in sorted(load_runs(run_dir).items()):
            for r in sorted(runs, key=lambda r: r["seed"]):
                if (r["dir"] / "lane_traces.csv").exists():
                    sources[name] = r["dir"] / "lane_traces.csv"
                    break
    if not sources:
        raise FileNotFoundError(f"plot_lane_traces: no lane_traces.csv in or under {run_dir}")
    traces = {name: _read_traces(p) for name, p in sources.items()}
    roads = sorted({r for t in traces.values() for r in t})
    ncol = min(3, len(roads))
    nrow = (len(roads) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.6 * nrow), squeeze=False)
    for ax, road in zip(axes.flat, roads):
        for name, t in traces.items():
            if road in t:
                ax.plot(np.arange(len(t[road])), t[road], lw=1.0, label=name)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylim(-1.05, 1.05)
        ax.set_title(road, fontsize=9)
        ax.set_xlabel("step (0.1 s)", fontsize=8)
        ax.set_ylabel("alpha", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(roads):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.tight_layout()
    out = Path(out_dir) if out_dir is not None else run_dir
    out.mkdir(parents=True, exist_ok=True)
    path = out / "fig28_lane_traces.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return [path]
