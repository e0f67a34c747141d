"""The evaluation pipeline: grid -> runs -> CSVs, Markdown tables and figures in one folder."""

from __future__ import annotations

from pathlib import Path

from .outputs import write_results
from .runner import run_grid
from .tables import markdown_report

__all__ = ["evaluate", "write_report"]


def write_report(out_dir, rows: list[dict], title: str = "Closed-loop evaluation") -> Path:
    """Write ``tables.md`` (performance, jerk, emergency stops) for summary ``rows``."""
    path = Path(out_dir) / "tables.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(markdown_report(rows, title=title))
    return path


def evaluate(cfg, out_dir) -> list[dict]:
    """Run ``cfg``'s grid and write summary.csv, runs/*.csv, tables.md and the PNGs.

    Returns the summary rows (one dict per run, see :data:`outputs.SUMMARY_COLUMNS`).
    """
    out = Path(out_dir)
    results = run_grid(cfg)
    rows = write_results(out, results)
    write_report(out, rows)
    plots = cfg.get("plots", True) if hasattr(cfg, "get") else getattr(cfg, "plots", True)
    if plots:
        from .plots import plot_evaluation
        plot_evaluation(out, rows, traces={r.spec.name: r.trace for r in results})
    return rows
