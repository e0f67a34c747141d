"""Markdown tables shaped like the appendix's Tables IV-IX.

Two tables from the summary rows of one or more evaluation folders:

* performance (Tables IV, VI, VIII): Experiment, Reward per second, Average speed, Average
  off-center (normalized), Average off-angle, Out of lane (near out of lane, percent);
* jerk (Tables V, VII, IX): first and second order speed jerk, first and second order steering
  jerk.

Rows are grouped by road shape ("Rectangle shape", ...) and, inside a shape, ordered as in the
paper: max speed 0.4 before 0.25, CCW before CW, the normal markings before the damaged (-D)
variant, the methods in the order given (e.g. GVF-BCQ then MPC). Experiments are named
``<method>-<max speed>-<CCW|CW>[-D]``. A third table lists emergency stops (runs that left the
lane), which the paper reports in its text.
"""

from __future__ import annotations

__all__ = ["PERFORMANCE_COLUMNS", "JERK_COLUMNS", "shape_name", "order_rows", "method_summary_table",
           "performance_table", "jerk_table", "emergency_table", "markdown_report"]

#: (header, summary key, format) in the paper's order.
PERFORMANCE_COLUMNS = (
    ("Reward per second ↑", "reward_per_s", "{:.4f}"),
    ("Average speed ↑", "avg_speed", "{:.4f}"),
    ("Average off-center (normalized) ↓", "avg_abs_alpha", "{:.4f}"),
    ("Average off-angle ↓", "avg_abs_beta", "{:.4f}"),
    ("Out of lane ↓", "near_out_of_lane", "pct"),
)
JERK_COLUMNS = (
    ("First order speed jerk ↓", "jerk1_speed", "{:.4f}"),
    ("Second order speed jerk ↓", "jerk2_speed", "{:.4f}"),
    ("First order steering jerk ↓", "jerk1_steer", "{:.4f}"),
    ("Second order steering jerk ↓", "jerk2_steer", "{:.4f}"),
)

_SHAPES = {"rectangle_round": "Rectangle shape", "oval": "Oval shape",
           "complex": "Complex shape"}


def shape_name(road: str) -> str:
    """The table's road group label ("rectangle_round" / "-D" -> "Rectangle shape")."""
    base = road[:-2] if road.endswith("-D") else road
    return _SHAPES.get(base, base.replace("_", " ").capitalize() + " shape")


def order_rows(rows: list[dict], methods: list[str] | None = None) -> list[dict]:
    """Rows in the paper's order (shape, -speed, CCW first, normal before -D, method)."""
    if methods is None:
        methods = list(dict.fromkeys(r["method"] for r in rows))
    shapes = list(dict.fromkeys(shape_name(r["road"]) for r in rows))
    paper = [s for s in _SHAPES.values() if s in shapes]
    shapes = paper + [s for s in shapes if s not in paper]

    def key(r):
        return (shapes.index(shape_name(r["road"])), -float(r["max_speed"]),
                0 if r["direction"] == "ccw" else 1, bool(r["damaged"]),
                methods.index(r["method"]) if r["method"] in methods else len(methods))
    return sorted(rows, key=key)


def _fmt(value, fmt: str) -> str:
    if value is None:
        return "-"
    if fmt == "pct":
        return f"{100.0 * float(value):.2f}%"
    return fmt.format(float(value))


def _table(rows: list[dict], columns, methods=None) -> str:
    head = "| Road | Experiment | " + " | ".join(c[0] for c in columns) + " |"
    sep = "|---|---|" + "---:|" * len(columns)
    lines = [head, sep]
    last = None
    for r in order_rows(rows, methods):
        shape = shape_name(r["road"])
        cells = [shape if shape != last else "", r["experiment"]]
        cells += [_fmt(r.get(key), fmt) for _, key, fmt in columns]
        lines.append("| " + " | ".join(cells) + " |")
        last = shape
    return "\n".join(lines)


def performance_table(rows: list[dict], methods: list[str] | None = None) -> str:
    """Tables IV / VI / VIII: reward, speed, off-center, off-angle, near out of lane."""
    return _table(rows, PERFORMANCE_COLUMNS, methods)


def jerk_table(rows: list[dict], methods: list[str] | None = None) -> str:
    """Tables V / VII / IX: first/second order jerk of the speed and steering actions."""
    return _table(rows, JERK_COLUMNS, methods)


def emergency_table(rows: list[dict], methods: list[str] | None = None) -> str:
    """Runs that left the lane (|alpha| > 1): road, experiment, time of the emergency stop."""
    stops = [r for r in order_rows(rows, methods) if r.get("left_lane")]
    if not stops:
        return "No run left the lane (no emergency stop)."
    lines = ["| Road | Experiment | Emergency stop at (s) | Distance driven (m) |",
             "|---|---|---:|---:|"]
    for r in stops:
        t = r.get("stop_time_s")
        lines.append(f"| {r['road']} | {r['experiment']} | "
                     f"{'-' if t is None else f'{t:.1f}'} | {r.get('distance_m') or 0.0:.2f} |")
    return "\n".join(lines)


def method_summary_table(rows: list[dict]) -> str:
    """One line per method x max speed x lane markings: runs, emergency stops, and the means of
    reward per second, |alpha|, near out of lane and first-order steering jerk over the runs
    (each run weighted equally; a stopped run's metrics cover the steps it drove)."""
    groups: dict = {}
    for r in rows:
        key = (r["method"], float(r["max_speed"]), bool(r["damaged"]))
        groups.setdefault(key, []).append(r)
    lines = ["| Method | Max speed (m/s) | Lane markings | Runs | Emergency stops | "
             "Reward per second | Average off-center | Out of lane | First order steering jerk |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|"]
    for (method, speed, damaged), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], -kv[0][1], kv[0][2])):
        mean = lambda k: sum(float(r[k]) for r in rs) / len(rs)  # noqa: E731
        stops = sum(bool(r["left_lane"]) for r in rs)
        lines.append(f"| {method} | {speed:g} | {'damaged' if damaged else 'intact'} | {len(rs)} | "
                     f"{stops} | {mean('reward_per_s'):.3f} | {mean('avg_abs_alpha'):.3f} | "
                     f"{100 * mean('near_out_of_lane'):.1f}% | {mean('jerk1_steer'):.4f} |")
    return "\n".join(lines)


def markdown_report(rows: list[dict], methods: list[str] | None = None,
                    title: str = "Closed-loop evaluation") -> str:
    """The full Markdown document: performance, jerk and emergency-stop tables."""
    durations = sorted({round(float(r["duration_s"]), 1) for r in rows})
    return "\n\n".join([
        f"# {title}",
        f"{len(rows)} runs; run durations (s): {', '.join(f'{d:g}' for d in durations)}. "
        "Out of lane = fraction of steps with |alpha| > 0.75 (near out of lane).",
        "## Summary per method",
        method_summary_table(rows),
        "## Performance (layout of Tables IV, VI, VIII)",
        performance_table(rows, methods),
        "## Jerk (layout of Tables V, VII, IX)",
        jerk_table(rows, methods),
        "## Emergency stops",
        emergency_table(rows, methods),
    ]) + "\n"
