"""Closed-loop results over several training seeds: means with 95% CIs and verdicts.

Input: summary rows (``summary.csv`` of each evaluation folder), each with a ``train_seed``
(None for controllers such as MPC, which have no training seed: their intervals come from the
runs alone). Output: one Markdown document with

* per method x max speed x markings: runs, seeds, emergency stops, and the mean of each metric
  over runs with its two-level bootstrap interval (seeds, then runs inside a seed);
* the paper's findings (``../shared/notes/method.md``): the measured effect, its interval and a
  verdict (``statistics.verdict``): holds / does not hold / not settled;
* side by side with the paper's printed reward per second (``paper_numbers``).
"""

from __future__ import annotations

from pathlib import Path

from .paper_numbers import paper_reward
from .statistics import Interval, bootstrap_difference, equivalence_verdict, hierarchical_bootstrap, verdict

__all__ = ["by_seed", "findings", "write_seed_report", "seed_report", "DAMAGED_MARGIN"]

#: Table VI's claim "keeps its scores on damaged markings" is tested as equivalence: the damaged
#: minus intact reward per second inside +-10% of the intact mean. [choice]
DAMAGED_MARGIN = 0.10

METRICS = (("reward_per_s", "Reward per second", ".3f"), ("avg_speed", "Average speed (m/s)", ".3f"),
           ("avg_abs_alpha", "Average off-center", ".3f"), ("near_out_of_lane", "Near out of lane", ".3f"),
           ("jerk1_steer", "First order steering jerk", ".4f"), ("left_lane", "Emergency stop rate", ".2f"))


def by_seed(rows: list[dict], key: str, **match) -> dict:
    """{train_seed: [value of ``key`` for each run]} over the rows matching every ``match``
    (``damaged``/``max_speed``/``method``/``road``/``direction``)."""
    out: dict = {}
    for r in rows:
        if all((float(r[k]) == float(v)) if k == "max_speed" else (r[k] == v) for k, v in match.items()):
            out.setdefault(r.get("train_seed"), []).append(float(r[key]))
    return out


def _cell(rows, key, **match) -> Interval | None:
    groups = by_seed(rows, key, **match)
    return hierarchical_bootstrap(groups) if groups else None


def _summary_table(rows: list[dict]) -> str:
    keys = sorted({(r["method"], float(r["max_speed"]), bool(r["damaged"])) for r in rows},
                  key=lambda k: (k[0], -k[1], k[2]))
    head = "| Method | Max speed (m/s) | Markings | Seeds | Runs | Emergency stops | " + \
        " | ".join(m[1] for m in METRICS[:-1]) + " |"
    lines = [head, "|---|---:|---|---:|---:|---:|" + "---:|" * (len(METRICS) - 1)]
    for method, speed, damaged in keys:
        match = {"method": method, "max_speed": speed, "damaged": damaged}
        groups = by_seed(rows, "left_lane", **match)
        runs = sum(len(v) for v in groups.values())
        stops = int(sum(sum(v) for v in groups.values()))
        seeds = len([s for s in groups if s is not None]) or "-"
        cells = [_cell(rows, key, **match).fmt(spec) for key, _, spec in METRICS[:-1]]
        lines.append(f"| {method} | {speed:g} | {'damaged' if damaged else 'intact'} | {seeds} | {runs} | "
                     f"{stops} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _stops_table(rows: list[dict]) -> str:
    """Emergency stops / runs per road and method (all speeds, directions and seeds)."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    roads = list(dict.fromkeys(r["road"] for r in rows))
    lines = ["| Road | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
    for road in roads:
        cells = []
        for m in methods:
            rs = [r for r in rows if r["road"] == road and r["method"] == m]
            cells.append(f"{sum(bool(r['left_lane']) for r in rs)} / {len(rs)}" if rs else "-")
        lines.append(f"| {road} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def findings(rows: list[dict]) -> list[dict]:
    """The paper's Jackal findings measured on ``rows`` (only those whose methods are present).

    Each: {"finding", "paper", "effect" (Interval), "verdict"}.
    """
    out = []

    def diff(key, a, b, expected, text, paper, **match):
        ga, gb = by_seed(rows, key, method=a, **match), by_seed(rows, key, method=b, **match)
        if ga and gb:
            eff = bootstrap_difference(ga, gb)
            out.append({"finding": text, "paper": paper, "effect": eff, "verdict": verdict(eff, expected)})

    diff("reward_per_s", "GVF-BCQ", "E2E-BCQ", +1, "GVF-BCQ minus E2E-BCQ, reward per second (all test runs)",
         "Table IV: 2.68 vs 1.26 (CCW), 2.29 vs -0.13 (CW)")
    diff("avg_speed", "GVF-BCQ", "E2E-BCQ", +1, "GVF-BCQ minus E2E-BCQ, average speed (m/s)",
         "E2E-BCQ 'too slow': 0.18 vs 0.32 m/s")
    diff("left_lane", "GVF-BCQ", "E2E-BCQ", -1, "GVF-BCQ minus E2E-BCQ, emergency-stop rate",
         "E2E-BCQ out of lane 54% of steps CW; GVF-BCQ never")
    # the oracle (algo=lowdim_bcq): what exact alpha and beta would give the same BCQ
    diff("left_lane", "GVF-BCQ", "LowDim-BCQ", +1, "GVF-BCQ minus the oracle (LowDim-BCQ), emergency-stop rate",
         "not in the paper: the gap the predictions leave to exact alpha, beta")
    diff("reward_per_s", "GVF-BCQ", "LowDim-BCQ", -1, "GVF-BCQ minus the oracle (LowDim-BCQ), reward per second",
         "not in the paper: the gap the predictions leave to exact alpha, beta")
    for speed in (0.4, 0.25):
        diff("reward_per_s", "GVF-BCQ", "MPC", +1, f"GVF-BCQ minus MPC, reward per second at {speed:g} m/s",
             "Table VIII: GVF-BCQ higher on every road and speed", max_speed=speed)
    diff("jerk1_steer", "GVF-BCQ", "MPC", -1, "GVF-BCQ minus MPC, first-order steering jerk",
         "Table IX: 0.10-0.23 vs 0.48-1.43")
    diff("near_out_of_lane", "MPC", "GVF-BCQ", +1, "MPC minus GVF-BCQ, near-out-of-lane fraction at 0.4 m/s",
         "Table VIII: MPC 20-91% vs GVF-BCQ 0-1.5%", max_speed=0.4)
    intact = by_seed(rows, "reward_per_s", method="GVF-BCQ", damaged=False)
    damaged = by_seed(rows, "reward_per_s", method="GVF-BCQ", damaged=True)
    if intact and damaged:
        eff = bootstrap_difference(damaged, intact)
        margin = DAMAGED_MARGIN * abs(hierarchical_bootstrap(intact).mean)
        out.append({"finding": f"GVF-BCQ damaged minus intact markings, reward per second "
                               f"(equivalent if inside +-{margin:.3f}, 10% of intact)",
                    "paper": "Table VI: rectangle 2.74 vs 2.68; oval 2.07 vs 2.40; complex 2.11 vs 2.35",
                    "effect": eff, "verdict": equivalence_verdict(eff, margin)})
    return out


def _findings_table(rows: list[dict]) -> str:
    lines = ["| Finding | Paper | Measured (mean [95% CI]) | Verdict |", "|---|---|---:|---|"]
    for f in findings(rows):
        lines.append(f"| {f['finding']} | {f['paper']} | {f['effect'].fmt()} | **{f['verdict']}** |")
    return "\n".join(lines)


def _paper_table(rows: list[dict]) -> str:
    cells = sorted({(r["method"], r["road"], float(r["max_speed"]), r["direction"]) for r in rows
                    if paper_reward(r["method"], r["road"], r["max_speed"], r["direction"]) is not None},
                   key=lambda c: (c[1], -c[2], c[3], c[0]))
    if not cells:
        return "No run matches a cell the paper prints."
    lines = ["| Experiment | Road | Paper reward/s | Ours, mean over seeds [95% CI] | Ours, stops / runs |",
             "|---|---|---:|---:|---:|"]
    for method, road, speed, direction in cells:
        match = {"method": method, "road": road, "max_speed": speed, "direction": direction}
        stops = by_seed(rows, "left_lane", **match)
        lines.append(f"| {method}-{speed:g}-{direction.upper()} | {road} | "
                     f"{paper_reward(method, road, speed, direction):.2f} | {_cell(rows, 'reward_per_s', **match).fmt()} | "
                     f"{int(sum(sum(v) for v in stops.values()))} / {sum(len(v) for v in stops.values())} |")
    return "\n".join(lines)


def seed_report(rows: list[dict], title: str = "Closed-loop evaluation over training seeds") -> str:
    """The Markdown document (see the module docstring)."""
    seeds = sorted({r["train_seed"] for r in rows if r.get("train_seed") is not None})
    durations = sorted({round(float(r["duration_s"]), 1) for r in rows if not r["left_lane"]})
    return "\n\n".join([
        f"# {title}",
        f"{len(rows)} runs; training seeds {seeds}; completed runs last {', '.join(f'{d:g}' for d in durations) or '-'} s. "
        "Means are over runs (a stopped run's metrics cover the steps it drove); intervals are 95% "
        "two-level bootstrap intervals (seeds, then runs within a seed; controllers: runs only). "
        "Near out of lane = fraction of steps with |alpha| > 0.75; emergency stop = |alpha| > 1.",
        "## Per method",
        _summary_table(rows),
        "## Emergency stops per road (stops / runs)",
        _stops_table(rows),
        "## The paper's findings",
        "Verdict: *holds* if the 95% interval lies on the paper's side of zero, *does not hold* if "
        "it lies on the other side, *not settled* if it contains zero.",
        _findings_table(rows),
        "## Side by side with the paper's printed numbers",
        _paper_table(rows),
    ]) + "\n"


def write_seed_report(path, rows: list[dict], title: str = "Closed-loop evaluation over training seeds") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(seed_report(rows, title))
    return path
