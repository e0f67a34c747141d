"""Evaluation output files: per-run trace CSVs and the summary CSV of metrics.

Layout of an evaluation folder::

    summary.csv                 one row per run (:data:`SUMMARY_COLUMNS`)
    runs/<run name>.csv         the per-step trace (:data:`~gvfrl.evaluation.runner.TRACE_COLUMNS`)
    runs/<run name>_trajectory.png
    tables.md                   the appendix's Tables IV-IX layout (see tables.py)
    distributions_<road>_<dir>.png

The readers return plain dicts/arrays so the plot app can redraw everything from the files.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .metrics import RunMetrics
from .runner import TRACE_COLUMNS, RunResult, base_road, is_damaged

__all__ = ["SUMMARY_COLUMNS", "METRIC_COLUMNS", "write_trace_csv", "read_trace_csv",
           "summary_row", "write_summary_csv", "read_summary_csv", "write_results",
           "is_evaluation_folder", "RUNS_DIR", "SUMMARY_FILE"]

RUNS_DIR = "runs"
SUMMARY_FILE = "summary.csv"
METRIC_COLUMNS = tuple(RunMetrics.__dataclass_fields__)
SUMMARY_COLUMNS = ("run", "experiment", "method", "road", "base_road", "damaged", "direction",
                   "max_speed", "seed") + METRIC_COLUMNS + ("stop_time_s", "distance_m", "laps")


def write_trace_csv(path, trace: dict) -> Path:
    """Write a trace (arrays keyed by TRACE_COLUMNS) as CSV with a header line."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.stack([np.asarray(trace[c], np.float64) for c in TRACE_COLUMNS], 1)
    np.savetxt(path, data, delimiter=",", header=",".join(TRACE_COLUMNS), comments="",
               fmt="%.9g")
    return path


def read_trace_csv(path) -> dict:
    """Read a trace CSV back into arrays keyed by its header's columns."""
    path = Path(path)
    with path.open() as f:
        header = f.readline().strip().split(",")
    missing = [c for c in ("t", "x", "y", "alpha", "beta", "speed", "steer", "target_speed")
               if c not in header]
    if missing:
        raise ValueError(f"{path}: not an evaluation trace (missing columns {missing})")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {c: data[:, i] for i, c in enumerate(header)}


def summary_row(res: RunResult) -> dict:
    """One summary row of a run."""
    s = res.spec
    row = {"run": s.name, "experiment": s.experiment, "method": s.method, "road": s.road,
           "base_road": base_road(s.road), "damaged": is_damaged(s.road),
           "direction": s.direction, "max_speed": s.max_speed, "seed": res.seed}
    row.update(res.metrics.as_dict())
    row.update(stop_time_s=res.stop_time_s, distance_m=res.distance_m, laps=res.laps)
    return row


def write_summary_csv(path, rows: list[dict]) -> Path:
    """Write summary rows (dicts with SUMMARY_COLUMNS) to CSV; None becomes an empty cell."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(SUMMARY_COLUMNS), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in SUMMARY_COLUMNS})
    return path


_INT = {"steps", "seed"}
_BOOL = {"left_lane", "damaged"}
_STR = {"run", "experiment", "method", "road", "base_road", "direction"}


def _parse(key: str, value: str, path: Path):
    if key in _STR:
        return value
    if key in _BOOL:
        if value not in ("True", "False"):
            raise ValueError(f"{path}: column {key!r} must be True/False, got {value!r}")
        return value == "True"
    if value == "":
        return None
    try:
        return int(value) if key in _INT else float(value)
    except ValueError:
        raise ValueError(f"{path}: column {key!r} holds {value!r}, not a number") from None


def read_summary_csv(path) -> list[dict]:
    """Read a summary CSV back into typed dicts (numbers, bools, None for empty cells)."""
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in SUMMARY_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: not an evaluation summary (missing columns {missing})")
        return [{k: _parse(k, v, path) for k, v in r.items() if k in SUMMARY_COLUMNS}
                for r in reader]


def is_evaluation_folder(folder) -> bool:
    """True when ``folder`` holds an evaluation summary CSV."""
    p = Path(folder) / SUMMARY_FILE
    if not p.is_file():
        return False
    with p.open() as f:
        head = f.readline().strip().split(",")
    return all(c in head for c in ("run", "experiment", "reward_per_s"))


def write_results(out_dir, results: list[RunResult]) -> list[dict]:
    """Write every run's trace CSV and the summary CSV; return the summary rows."""
    out = Path(out_dir)
    rows = []
    for res in results:
        write_trace_csv(out / RUNS_DIR / f"{res.spec.name}.csv", res.trace)
        rows.append(summary_row(res))
    write_summary_csv(out / SUMMARY_FILE, rows)
    return rows


def finite(x) -> bool:
    """True for a finite number."""
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)
