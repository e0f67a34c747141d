"""``python -m gvfrl.plot FOLDER [FOLDER ...]``: redraw the figures of training and evaluation.

What each folder gets, by what it holds (all that apply), and an ``index.md`` in FOLDER that
links every written file with one line each:

* TorchRL CSVLogger output (``<exp>/scalars/<name>.csv``, found recursively): per experiment
  (one learner of one run), ``<exp>/training.png`` (losses, TD errors, discriminator, rho_bar,
  ... as one multi-panel figure) and, where it logged evaluations on test tracks,
  ``<exp>/evaluation.png``; ``--per-scalar`` adds one PNG per scalar (``scalars/<name>.png``).
* TORCS-like runs (``ddpg/scalars``, :mod:`gvfrl.evaluation.torcs_plots`) in a sweep (a Hydra
  multirun or any folder with several runs): the paper's Figs. 23-27 (mean +- std over seeds),
  ``final_table.md`` and, with lane traces, Fig. 28, in ``<FOLDER>/figures/``.
* another Hydra multirun (numbered subfolders with ``.hydra/overrides.yaml``): mean +- std of
  every scalar over the seeds of each group of non-seed overrides, in ``aggregate/``
  (``aggregate.csv`` and the multi-panel ``sweep.png``).
* evaluation output (``summary.csv`` from ``python -m gvfrl.evaluate``, found recursively):
  tables.md and the distribution and trajectory figures; with several evaluation folders,
  also combined tables and distributions (all methods side by side) in the first FOLDER.

Exit status 0; 2 when a folder does not exist or holds nothing to plot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["main", "plot_folder", "plot_evaluations", "write_index", "INDEX_FILE",
           "SWEEP_DIR"]

INDEX_FILE = "index.md"
#: where the TORCS sweep figures (Figs. 23-28) go, below the plotted folder
SWEEP_DIR = "figures"


def _evaluation_folders(folder: Path) -> list[Path]:
    from gvfrl.evaluation.outputs import SUMMARY_FILE, is_evaluation_folder
    found = [p.parent for p in folder.rglob(SUMMARY_FILE) if is_evaluation_folder(p.parent)]
    return sorted(set(found))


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


def _run_title(scalars_dir: Path, root: Path) -> str:
    """``run <folder relative to root> (<overrides>), <experiment>`` for titles and the index."""
    from gvfrl.evaluation import curves
    exp = scalars_dir.parent
    run = exp.parent
    rel = run.relative_to(root).as_posix() if run != root and run.is_relative_to(root) else ""
    label = f"run {rel or run.name}"
    if (run / ".hydra" / "overrides.yaml").is_file():
        label += f" ({', '.join(curves.read_overrides(run))})"
    return f"{label}, {exp.name}"


def _torcs_sweep(folder: Path, log) -> list[Path]:
    """Figs. 23-28 for the TORCS-like runs under ``folder`` when there are several."""
    from gvfrl.evaluation import torcs_plots
    runs = torcs_plots.find_runs(folder)
    if len(runs) < 2:
        return []
    out = folder / SWEEP_DIR
    written = torcs_plots.plot_multirun(folder, out)
    if any((r / "lane_traces.csv").exists() for r in runs):
        written += torcs_plots.plot_lane_traces(folder, out)
    log(f"gvfrl.plot: TORCS sweep {folder}: {len(runs)} runs")
    return written


def plot_folder(folder, smooth: float = 0.9, trajectories: bool = True, log=print,
                per_scalar: bool = False) -> list[Path]:
    """Draw everything ``folder`` holds (see the module docstring) and write its
    ``index.md``; return the written paths (the index last)."""
    from gvfrl.evaluation import curves

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"gvfrl.plot: no folder {folder}")
    written: list[Path] = []
    for sd in curves.find_scalar_dirs(folder):
        written += curves.plot_experiment(sd, smooth=smooth, per_scalar=per_scalar,
                                          label=_run_title(sd, folder))
        log(f"gvfrl.plot: scalars {sd}")
    torcs = _torcs_sweep(folder, log)
    written += torcs
    if curves.is_multirun(folder) and not torcs:
        written += curves.plot_multirun(folder, per_scalar=per_scalar)
        log(f"gvfrl.plot: multirun {folder}: {len(curves.multirun_runs(folder))} runs")
    evals = _evaluation_folders(folder)
    if evals:
        written += plot_evaluations(evals, folder, trajectories, log=log)
    if written:
        written.append(write_index(folder, written))
    return written


# ----------------------------------------------------------------------------------------------
# index.md
# ----------------------------------------------------------------------------------------------
#: section of the index -> its heading, in order
SECTIONS = {"sweep": "Sweeps (mean ± std over seeds)", "run": "Runs",
            "evaluation": "Closed-loop evaluation", "scalar": "Per-scalar figures"}


def _describe(path: Path, root: Path) -> tuple[str, str]:
    """(section, one-line description) of a file the plot app wrote."""
    from gvfrl.evaluation import curves, torcs_plots
    name, parent = path.name, path.parent
    if path.suffix == ".png" and "scalars" in path.parts[:-1]:
        return "scalar", f"one scalar: {path.stem}"
    if name == curves.TRAINING_FIGURE:
        return "run", f"{_run_title(parent / 'scalars', root)}: training curves"
    if name == curves.EVALUATION_FIGURE:
        return "run", (f"{_run_title(parent / 'scalars', root)}: evaluation on the test "
                       f"tracks during training")
    if name == curves.SWEEP_FIGURE:
        return "sweep", "every scalar, one panel each, one curve per group of overrides"
    if name == curves.AGGREGATE_CSV:
        return "sweep", "the sweep's numbers: scalar, group, step, mean, std, n"
    if path.stem in torcs_plots.FIGURES:
        return "sweep", torcs_plots.FIGURES[path.stem][0]
    if name == torcs_plots.LANE_TRACES_FIGURE:
        return "sweep", "Fig. 28: lane centeredness in the final evaluation (first seed per agent)"
    if name == "final_table.md":
        return "sweep", "last evaluation per agent, mean ± std over seeds"
    if parent.name == "aggregate" and path.suffix == ".png":
        return "scalar", f"one scalar over the sweep: {path.stem}"
    if name == "tables.md":
        from gvfrl.evaluation.outputs import SUMMARY_FILE
        which = "" if (parent / SUMMARY_FILE).exists() else ", all methods"
        return "evaluation", f"performance, jerk and emergency-stop tables{which}"
    if name.startswith("distributions_"):
        road, _, direction = path.stem.removeprefix("distributions_").rpartition("_")
        from gvfrl.evaluation.outputs import SUMMARY_FILE
        which = "" if (parent / SUMMARY_FILE).exists() else ", all methods side by side"
        return "evaluation", (f"distributions of α, β, speed and actions (Figs. 16-19), "
                              f"{road} {direction.upper()}{which}")
    if name.endswith("_trajectory.png"):
        return "evaluation", f"trajectory of {name.removesuffix('_trajectory.png')}"
    return "run", name


def write_index(folder, written: list[Path]) -> Path:
    """``<folder>/index.md``: one Markdown link per written file, grouped by kind, with a
    one-line description; per-scalar PNGs are summed up as one line per folder."""
    from gvfrl.evaluation import curves
    folder = Path(folder)
    sections: dict[str, list[str]] = {k: [] for k in SECTIONS}
    scalar_dirs: dict[Path, int] = {}
    order = {curves.TRAINING_FIGURE: 0, curves.EVALUATION_FIGURE: 1}
    for path in sorted(dict.fromkeys(Path(p) for p in written),
                       key=lambda p: (p.parent, order.get(p.name, 2), p.name)):
        if path.name == INDEX_FILE:
            continue
        section, text = _describe(path, folder)
        if section == "scalar":
            scalar_dirs[path.parent] = scalar_dirs.get(path.parent, 0) + 1
            continue
        rel = path.relative_to(folder).as_posix() if path.is_relative_to(folder) else str(path)
        sections[section].append(f"- [{rel}]({rel}): {text}")
    for d, n in sorted(scalar_dirs.items()):
        rel = d.relative_to(folder).as_posix() if d.is_relative_to(folder) else str(d)
        sections["scalar"].append(f"- [{rel}/]({rel}/): {n} per-scalar PNGs")
    lines = [f"# Figures in {folder}", "", "Written by `python -m gvfrl.plot`."]
    for key, heading in SECTIONS.items():
        if sections[key]:
            lines += ["", f"## {heading}", "", *sections[key]]
    path = folder / INDEX_FILE
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="python -m gvfrl.plot", description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", type=Path, help="training, multirun or evaluation "
                                                          "output folders")
    ap.add_argument("--smooth", type=float, default=0.9,
                    help="EMA weight of the smoothed curves, in [0, 1) (default 0.9)")
    ap.add_argument("--no-trajectories", action="store_true",
                    help="skip the per-run trajectory PNGs of evaluation folders")
    ap.add_argument("--per-scalar", action="store_true",
                    help="also one PNG per scalar (per run and for a sweep)")
    args = ap.parse_args(argv)
    if not 0.0 <= args.smooth < 1.0:
        ap.error(f"--smooth must be in [0, 1), got {args.smooth}")
    status = 0
    evals_all: list[Path] = []
    first: list[Path] = []
    for folder in args.folders:
        try:
            written = plot_folder(folder, args.smooth, not args.no_trajectories,
                                  per_scalar=args.per_scalar)
        except (FileNotFoundError, ValueError) as err:
            print(f"gvfrl.plot: error: {err}", file=sys.stderr)
            status = 2
            continue
        if not written:
            print(f"gvfrl.plot: error: nothing to plot in {folder} (no scalars/*.csv, "
                  f"multirun or summary.csv)", file=sys.stderr)
            status = 2
        evals_all += _evaluation_folders(folder)
        if folder == args.folders[0]:
            first = written
        print(f"gvfrl.plot: {folder}: {len(written)} files written, index in "
              f"{Path(folder) / INDEX_FILE}")
    if len(args.folders) > 1 and len(set(evals_all)) > 1:
        combined = plot_evaluations(sorted(set(evals_all)), args.folders[0], trajectories=False,
                                    per_folder=False)
        write_index(args.folders[0], first + combined)
        print(f"gvfrl.plot: combined tables and distributions in {args.folders[0]}")
    return status


if __name__ == "__main__":
    sys.exit(main())
