"""``python -m gvfrl.plot FOLDER [FOLDER ...]``: redraw the figures of training and evaluation.

What each folder gets, by what it holds (all that apply):

* TorchRL CSVLogger output (``<exp>/scalars/<name>.csv``, found recursively): every scalar's
  curve, raw and smoothed, as ``scalars/<name>.png`` and an overview ``<exp>/curves.png``.
* a Hydra multirun folder (numbered subfolders with ``.hydra/overrides.yaml``): mean +- std
  of every scalar over the seeds of each group of non-seed overrides, in ``aggregate/``;
  also ``gvfrl.agents.ddpg_plots.plot_multirun(folder, out_dir)`` when that module exists.
* Hydra run folders (``.hydra/``): ``gvfrl.agents.ddpg_plots.plot_lane_traces(run, out)``
  when that module exists.
* evaluation output (``summary.csv`` from ``python -m gvfrl.evaluate``, found recursively):
  tables.md and the distribution and trajectory figures; with several evaluation folders,
  also combined tables and distributions (all methods side by side) in the first FOLDER.

Exit status 0; 2 when a folder does not exist or holds nothing to plot.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

__all__ = ["main", "plot_folder"]


def _ddpg_plots():
    """``gvfrl.agents.ddpg_plots`` if it exists (written by another part), else None."""
    try:
        return importlib.import_module("gvfrl.agents.ddpg_plots")
    except ModuleNotFoundError as err:
        if err.name in ("gvfrl.agents.ddpg_plots",):
            return None
        raise


def _call_hook(mod, fn_name: str, *args, log=print) -> list:
    fn = getattr(mod, fn_name, None) if mod is not None else None
    if fn is None:
        return []
    try:
        out = fn(*args)
    except Exception as err:  # another part's plotting must not stop ours
        log(f"gvfrl.plot: warning: ddpg_plots.{fn_name}{tuple(str(a) for a in args)} "
            f"failed: {type(err).__name__}: {err}")
        return []
    return list(out) if isinstance(out, (list, tuple)) else ([out] if out else [])


def _evaluation_folders(folder: Path) -> list[Path]:
    from gvfrl.evaluation.outputs import SUMMARY_FILE, is_evaluation_folder
    found = [p.parent for p in folder.rglob(SUMMARY_FILE) if is_evaluation_folder(p.parent)]
    return sorted(set(found))


def _hydra_run_dirs(folder: Path) -> list[Path]:
    return sorted({p.parent for p in folder.rglob(".hydra") if p.is_dir()})


def plot_evaluations(folders: list[Path], combined_out: Path, trajectories: bool = True,
                     log=print, per_folder: bool = True) -> list[Path]:
    """Redraw each evaluation folder; with several, combined tables/distributions too."""
    from gvfrl.evaluation.outputs import SUMMARY_FILE, read_summary_csv
    from gvfrl.evaluation.plots import plot_evaluation
    from gvfrl.evaluation.report import write_report

    written: list[Path] = []
    all_rows = []
    for ev in folders:
        rows = read_summary_csv(ev / SUMMARY_FILE)
        if per_folder:
            written.append(write_report(ev, rows))
            written += plot_evaluation(ev, rows, trajectories=trajectories)
            log(f"gvfrl.plot: evaluation {ev}: {len(rows)} runs")
        all_rows += [dict(r, _folder=str(ev)) for r in rows]
    if len(folders) > 1:
        seen = set()
        unique = []
        for r in all_rows:  # the same run name twice (e.g. two seeds) keeps the first
            if r["run"] not in seen:
                seen.add(r["run"])
                unique.append(r)
        combined_out.mkdir(parents=True, exist_ok=True)
        written.append(write_report(combined_out, unique, title="Closed-loop evaluation "
                                                                "(combined)"))
        written += plot_evaluation(None, unique, out_dir=combined_out, trajectories=False)
    return written


def plot_folder(folder, smooth: float = 0.9, trajectories: bool = True, log=print) -> list[Path]:
    """Draw everything ``folder`` holds (see the module docstring); return written paths."""
    from gvfrl.evaluation import curves

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"gvfrl.plot: no folder {folder}")
    written: list[Path] = []
    for sd in curves.find_scalar_dirs(folder):
        written += curves.plot_experiment(sd, smooth=smooth)
        log(f"gvfrl.plot: scalars {sd}")
    ddpg = _ddpg_plots()
    if curves.is_multirun(folder):
        written += curves.plot_multirun(folder)
        written += _call_hook(ddpg, "plot_multirun", folder, folder / "aggregate", log=log)
        log(f"gvfrl.plot: multirun {folder}: {len(curves.multirun_runs(folder))} runs")
    if ddpg is not None:
        for run in _hydra_run_dirs(folder):
            written += _call_hook(ddpg, "plot_lane_traces", run, run, log=log)
    evals = _evaluation_folders(folder)
    if evals:
        written += plot_evaluations(evals, folder, trajectories, log=log)
    return written


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="python -m gvfrl.plot", description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", type=Path, help="training, multirun or evaluation "
                                                          "output folders")
    ap.add_argument("--smooth", type=float, default=0.9,
                    help="EMA weight of the smoothed curves, in [0, 1) (default 0.9)")
    ap.add_argument("--no-trajectories", action="store_true",
                    help="skip the per-run trajectory PNGs of evaluation folders")
    args = ap.parse_args(argv)
    if not 0.0 <= args.smooth < 1.0:
        ap.error(f"--smooth must be in [0, 1), got {args.smooth}")
    status = 0
    evals_all: list[Path] = []
    for folder in args.folders:
        try:
            written = plot_folder(folder, args.smooth, not args.no_trajectories)
        except (FileNotFoundError, ValueError) as err:
            print(f"gvfrl.plot: error: {err}", file=sys.stderr)
            status = 2
            continue
        if not written:
            print(f"gvfrl.plot: error: nothing to plot in {folder} (no scalars/*.csv, "
                  f"multirun or summary.csv)", file=sys.stderr)
            status = 2
        evals_all += _evaluation_folders(folder)
        print(f"gvfrl.plot: {folder}: {len(written)} files written")
    if len(args.folders) > 1 and len(set(evals_all)) > 1:
        plot_evaluations(sorted(set(evals_all)), args.folders[0], trajectories=False,
                         per_folder=False)
        print(f"gvfrl.plot: combined tables and distributions in {args.folders[0]}")
    return status


if __name__ == "__main__":
    sys.exit(main())
