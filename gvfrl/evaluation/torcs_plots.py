"""Curves of the TORCS-like runs: mean +- std over seeds (Figs. 23-27) and lane traces (Fig. 28).

A *run directory* is what :func:`gvfrl.agents.ddpg_trainer.train` writes: ``run_info.json`` (name,
agent, seed), ``ddpg/scalars/<name>.csv`` (TorchRL CSVLogger, ``step,value`` rows; step =
environment frames), ``lane_traces.csv`` and ``summary.json`` once finished. A *multirun
directory* is any folder holding run directories at any depth (Hydra's
``multirun/<date>/<time>/<job>``).

Public functions (called by ``python -m gvfrl.plot``):

* :func:`plot_multirun` ``(multirun_dir, out_dir=None) -> list[Path]``: Figs. 23-27 in the
  paper's layout (Fig. 23: three panels (a) critic, (b) predictors, (c) behavior; Figs. 24-27:
  one panel per test track plus their mean), one curve and a +-std band per agent, and
  ``final_table.md``;
* :func:`plot_lane_traces` ``(run_dir, out_dir=None) -> list[Path]`` (Fig. 28);
* :func:`load_runs` and :func:`aggregate` for tables.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .curves import LABELS, mean_std, read_scalar_csv  # noqa: E402
from .figures import outside_legend, panel_grid, save  # noqa: E402

__all__ = ["find_runs", "load_runs", "aggregate", "plot_multirun", "plot_lane_traces",
           "final_table", "FIGURES", "LANE_TRACES_FIGURE"]

#: figure file stem -> (title, [(panel title, y label, scalar pattern)]); "{road}" in a pattern
#: expands to one panel per test track and their mean.
FIGURES = {
    "fig23_learning_curves": ("Fig. 23: learning curves (mean ± std over seeds)", [
        ("(a) critic", "Q-value (train batch)", "train_q_value"),
        ("(b) predictors", "mean squared TD error of the GVFs", "train_td_error_mean"),
        ("(c) behavior", "behavior discriminator loss (BCE)", "train_loss_behavior")]),
    "fig24_episode_length": ("Fig. 24: mean episode length on the test tracks during training", [
        ("{road}", LABELS["episode_length"], "eval_episode_length_{road}")]),
    "fig25_lane_centeredness": ("Fig. 25: mean lane centeredness during training", [
        ("{road}", LABELS["mean_abs_alpha"], "eval_mean_abs_alpha_{road}")]),
    "fig26_road_angle": ("Fig. 26: mean road angle during training", [
        ("{road}", LABELS["mean_abs_beta"], "eval_mean_abs_beta_{road}")]),
    "fig27_speed_jerk": ("Fig. 27: std of the change in target-speed action during training", [
        ("{road}", LABELS["speed_jerk_std"], "eval_speed_jerk_std_{road}")]),
}
LANE_TRACES_FIGURE = "fig28_lane_traces.png"
#: duration of one step of the TORCS-like env (s): 10 Hz
STEP_S = 0.1


def find_runs(root) -> list[Path]:
    """Run directories (holding ``ddpg/scalars``) under ``root`` (``root`` itself included)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"find_runs: {root} is not a directory")
    return sorted({p.parent.parent for p in root.rglob("scalars") if p.parent.name == "ddpg" and p.is_dir()})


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
        scalars = {p.stem: read_scalar_csv(p) for p in sorted((d / "ddpg" / "scalars").glob("*.csv"))}
        runs[str(info.get("name", d.name))].append({"dir": d, "seed": info.get("seed", 0), "scalars": scalars})
    return dict(runs)


def aggregate(runs: list[dict], scalar: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """Mean and std over runs of ``scalar`` on the steps all of them logged
    (:func:`gvfrl.evaluation.curves.mean_std`).

    Returns ``(steps, mean, std, n_runs)`` or None when no run has the scalar.
    """
    return mean_std([r["scalars"][scalar] for r in runs if scalar in r["scalars"]])


def _roads(runs_by_name: dict) -> list[str]:
    roads = set()
    for runs in runs_by_name.values():
        for r in runs:
            roads |= {k[len("eval_episode_length_"):] for k in r["scalars"] if k.startswith("eval_episode_length_")}
    roads.discard("mean")
    return sorted(roads) + ["mean"]


def _panels(panels: list, roads: list[str]) -> list[tuple[str, str, str]]:
    out = []
    for title, ylabel, pattern in panels:
        if "{road}" in pattern:
            out += [(title.format(road=r if r != "mean" else "mean of the test tracks"), ylabel,
                     pattern.format(road=r)) for r in roads]
        else:
            out.append((title, ylabel, pattern))
    return out


def status_table(runs_by_name: dict) -> str:
    """Markdown table of every run: agent, seed, frames logged so far (the last evaluation's),
    finished (``summary.json``), wall-clock minutes of training when finished."""
    lines = ["| agent | seed | frames evaluated | finished | wall min |", "|---|---:|---:|---|---:|"]
    for name, runs in sorted(runs_by_name.items()):
        for r in sorted(runs, key=lambda r: r["seed"]):
            ev = r["scalars"].get("eval_episode_length_mean")
            frames = int(ev[0][-1]) if ev is not None and len(ev[0]) else 0
            summary = r["dir"] / "summary.json"
            wall = f"{json.loads(summary.read_text()).get('wall_s', 0) / 60:.0f}" if summary.exists() else "-"
            lines.append(f"| {name} | {r['seed']} | {frames} | {'yes' if summary.exists() else 'no'} | {wall} |")
    return "\n".join(lines) + "\n"


def plot_multirun(multirun_dir, out_dir=None, finished_only: bool = False,
                  tables_finished_only: bool = False) -> list[Path]:
    """Mean +- std curves over seeds for every figure of :data:`FIGURES`; returns the files.

    Writes ``<out_dir>/<figure>.png`` (one panel per test track for the eval figures, plus
    their mean; one legend below the panels) and ``<out_dir>/final_table.md`` (last
    evaluation, mean +- std over seeds) and ``<out_dir>/runs.md`` (:func:`status_table`).
    ``out_dir`` defaults to ``multirun_dir``; ``finished_only`` ignores unfinished runs;
    ``tables_finished_only`` draws the curves of every run (so far) but computes the final
    tables from the finished runs only (a sweep still running). A figure none of whose
    scalars was logged is not written.
    """
    runs_by_name = load_runs(multirun_dir, finished_only)
    if not runs_by_name:
        raise FileNotFoundError(f"plot_multirun: no run directory (ddpg/scalars) under {multirun_dir}")
    out = Path(out_dir) if out_dir is not None else Path(multirun_dir)
    out.mkdir(parents=True, exist_ok=True)
    roads = _roads(runs_by_name)
    colors = {name: f"C{i % 10}" for i, name in enumerate(sorted(runs_by_name))}
    written: list[Path] = []
    for stem, (title, spec) in FIGURES.items():
        panels = _panels(spec, roads)
        fig, axes = panel_grid(len(panels), cols=4 if len(panels) > 3 else 3, width=3.8,
                               height=2.9)
        drawn = False
        for ax, (ptitle, ylabel, scalar) in zip(axes, panels):
            for name, runs in sorted(runs_by_name.items()):
                agg = aggregate(runs, scalar)
                if agg is None:
                    continue
                steps, mean, std, n = agg
                ax.plot(steps, mean, color=colors[name], label=f"{name} (n={n})", lw=1.2)
                ax.fill_between(steps, mean - std, mean + std, color=colors[name], alpha=0.2,
                                lw=0)
                drawn = True
            ax.set_title(ptitle, fontsize=9)
            ax.set_xlabel("environment frames", fontsize=8)
            ax.set_ylabel(ylabel, fontsize=7, wrap=True)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        if not drawn:
            plt.close(fig)
            continue
        outside_legend(fig, axes, title="agent (n = seeds); band: ± std over seeds")
        written.append(save(fig, out / f"{stem}.png", title, dpi=90))
    final = runs_by_name
    if tables_finished_only:
        final = {n: [r for r in runs if (r["dir"] / "summary.json").exists()] for n, runs in runs_by_name.items()}
        final = {n: runs for n, runs in final.items() if runs}
    table = out / "final_table.md"
    table.write_text(final_table(final, roads) + "\n" + findings_table(final, roads))
    status = out / "runs.md"
    status.write_text(status_table(runs_by_name))
    written += [table, status]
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


#: (agent a, agent b, metric, expected sign of a - b, the paper's claim) for findings_table
TORCS_FINDINGS = (
    ("gvf_ddpg", "ddpg_image", "episode_length", +1, "GVF-DDPG learns to drive; DDPG-Image is unstable (Fig. 24)"),
    ("gvf_ddpg", "ddpg_image", "mean_abs_alpha", -1, "GVF-DDPG keeps the lane centre better (Fig. 25)"),
    ("gvf_ddpg", "ddpg_image", "mean_abs_beta", -1, "GVF-DDPG keeps the road angle smaller (Fig. 26)"),
    ("gvf_ddpg", "ddpg_image", "speed_jerk_std", -1, "GVF-DDPG controls its speed more smoothly (Fig. 27)"),
    ("gvf_ddpg", "gvf_ddpg_myopic", "mean_abs_alpha", -1, "multi-horizon beats myopic (gamma = 0) predictions"),
    ("gvf_ddpg", "gvf_ddpg_myopic", "mean_abs_beta", -1, "multi-horizon beats myopic on road angle (Fig. 26)"),
    ("gvf_ddpg", "gvf_ddpg_single", "mean_abs_alpha", -1, "multi-horizon beats the single gamma = 0.95"),
    ("gvf_ddpg", "gvf_ddpg_single", "mean_abs_beta", -1, "multi-horizon beats single gamma on road angle"),
    ("ddpg_lowdim", "ddpg_image", "episode_length", +1, "DDPG-LowDim (alpha, beta given) does well"),
)


def final_values(runs: list[dict], metric: str, roads: list[str]) -> dict:
    """{seed: [last evaluation of ``metric`` on each test track]} (the tracks' mean excluded)."""
    out = {}
    for r in runs:
        vals = [r["scalars"][f"eval_{metric}_{road}"][1][-1] for road in roads
                if road != "mean" and f"eval_{metric}_{road}" in r["scalars"]]
        if vals:
            out[r["seed"]] = vals
    return out


def findings_table(runs_by_name: dict, roads: list[str]) -> str:
    """The appendix's TORCS claims at the last evaluation: a - b over seeds and tracks with its
    95% two-level bootstrap interval (seeds, then tracks) and the verdict."""
    from .statistics import bootstrap_difference, verdict
    lines = ["## The paper's TORCS findings at the last evaluation", "",
             "a minus b, mean over seeds and test tracks [95% two-level bootstrap interval: seeds, then "
             "tracks]. A short episode's mean |alpha| covers only the steps it drove.", "",
             "| claim | a | b | metric | a minus b | seeds (a, b) | verdict |", "|---|---|---|---|---:|---|---|"]
    for a, b, metric, sign, claim in TORCS_FINDINGS:
        va, vb = final_values(runs_by_name.get(a, []), metric, roads), final_values(runs_by_name.get(b, []), metric, roads)
        if not va or not vb:
            continue
        eff = bootstrap_difference(va, vb)
        lines.append(f"| {claim} | {a} | {b} | {metric} | {eff.fmt()} | {len(va)}, {len(vb)} | "
                     f"**{verdict(eff, sign) if min(len(va), len(vb)) > 1 else 'not settled (one seed)'}** |")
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
    colors = {name: f"C{i % 10}" for i, name in enumerate(traces)}
    fig, axes = panel_grid(len(roads), cols=3, width=4.0, height=2.7)
    for ax, road in zip(axes, roads):
        for name, t in traces.items():
            if road in t:
                ax.plot(np.arange(len(t[road])) * STEP_S, t[road], lw=1.0, color=colors[name],
                        label=name)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylim(-1.05, 1.05)
        ax.set_title(road, fontsize=9)
        ax.set_xlabel("time (s)", fontsize=8)
        ax.set_ylabel("lane centeredness α", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    outside_legend(fig, axes, title="agent")
    out = Path(out_dir) if out_dir is not None else run_dir
    return [save(fig, out / LANE_TRACES_FIGURE, "Fig. 28: lane centeredness in the final "
                                                  "evaluation", dpi=90)]
