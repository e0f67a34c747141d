"""The report of ``bench/augment_seeds.py``: prediction errors and closed loop per augmentation.

Reads ``<out>/<variant>/seed<k>/{predictions/states.csv, eval_demo/summary.csv,
eval_test/summary.csv}`` (whatever exists) and writes into the report folder:

* ``report.md``: per road group and prediction, the MAE and correlation with the Monte Carlo
  truth, mean over seeds with a 95% t-interval, and the paired difference to flip only (same
  seed, same data, the same states); the training-to-test gap; closed-loop emergency stops and
  reward per second on the demo and test grids (two-level bootstrap intervals);
* ``per_seed.csv``: every (variant, seed, group, prediction) MAE and correlation;
* ``prediction_errors.png``: MAE per horizon on the groups, one line per variant with its CI.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from gvfrl.evaluation.outputs import read_summary_csv
from gvfrl.evaluation.seed_report import by_seed
from gvfrl.evaluation.statistics import bootstrap_difference, hierarchical_bootstrap, paired_t_interval, t_interval

SHOWN = ["alpha@0", "alpha@0.9", "alpha@0.95", "beta@0", "beta@0.9", "beta@0.95"]


def _states(path: Path) -> tuple[list[str], dict[str, np.ndarray], list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    preds = [k[len("pred_"):] for k in rows[0] if k.startswith("pred_")]
    cols = {f"{p}_{k}": np.array([float(r[f"{k}_{p}"]) for r in rows]) for p in preds for k in ("true", "pred")}
    return preds, cols, [r["road"] for r in rows]


def prediction_metrics(path: Path, groups: dict[str, list[str]]) -> dict:
    """{(group, prediction): (MAE, correlation)} over the states of ``path`` on each group's roads."""
    preds, cols, roads = _states(path)
    roads = np.array(roads)
    out = {}
    for g, members in groups.items():
        m = np.isin(roads, members)
        if not m.any():
            continue
        for p in preds:
            t, y = cols[f"{p}_true"][m], cols[f"{p}_pred"][m]
            corr = float(np.corrcoef(t, y)[0, 1]) if t.std() > 0 and y.std() > 0 else float("nan")
            out[g, p] = (float(np.abs(y - t).mean()), corr)
    return out


def _collect(out: Path, variants: list[str], groups: dict) -> tuple[dict, dict, dict]:
    metrics, demo, test = {}, {}, {}
    for v in variants:
        for sdir in sorted((out / v).glob("seed*")):
            seed = int(sdir.name[4:])
            if (sdir / "predictions" / "states.csv").exists():
                metrics[v, seed] = prediction_metrics(sdir / "predictions" / "states.csv", groups)
            for name, store in (("eval_demo", demo), ("eval_test", test)):
                if (sdir / name / "summary.csv").exists():
                    store[v, seed] = [{**r, "train_seed": seed, "method": v} for r in read_summary_csv(sdir / name / "summary.csv")]
    return metrics, demo, test


def _prediction_tables(metrics: dict, variants: list[str], groups: dict) -> list[str]:
    lines = []
    seeds_of = {v: sorted(s for (vv, s) in metrics if vv == v) for v in variants}
    for g in groups:
        lines += [f"### {g} ({', '.join(groups[g])})", "",
                  "MAE, mean over seeds [95% t-interval]; the row below each variant is its paired "
                  "difference to flip (negative = smaller error). Correlation in the last columns.", "",
                  "| variant | seeds | " + " | ".join(f"MAE {p}" for p in SHOWN) + " | corr alpha@0 | corr beta@0.95 |",
                  "|---|---:|" + "---:|" * (len(SHOWN) + 2)]
        for v in variants:
            seeds = [s for s in seeds_of[v] if (g, SHOWN[0]) in metrics[v, s]]
            if not seeds:
                continue
            cells = [t_interval([metrics[v, s][g, p][0] for s in seeds]).fmt() for p in SHOWN]
            corr = [t_interval([metrics[v, s][g, p][1] for s in seeds]).fmt(".2f") for p in ("alpha@0", "beta@0.95")]
            lines.append(f"| {v} | {len(seeds)} | " + " | ".join(cells + corr) + " |")
            both = [s for s in seeds if ("flip", s) in metrics]
            if v != "flip" and len(both) >= 2:
                d = [paired_t_interval([metrics[v, s][g, p][0] for s in both],
                                       [metrics["flip", s][g, p][0] for s in both]) for p in SHOWN]
                lines.append(f"| minus flip | {len(both)} | " + " | ".join(
                    ("**" + x.fmt("+.3f") + "**") if x.excludes_zero() else x.fmt("+.3f") for x in d) + " | | |")
        lines.append("")
    return lines


def _gap_table(metrics: dict, variants: list[str], train_group: str, test_groups: list[str]) -> list[str]:
    """Mean MAE over the shown predictions: test group minus the roads the data came from."""
    lines = ["| variant | seeds | " + " | ".join(f"{g} minus {train_group}" for g in test_groups) + " |",
             "|---|---:|" + "---:|" * len(test_groups)]
    for v in variants:
        seeds = sorted(s for (vv, s) in metrics if vv == v)
        if not seeds:
            continue
        cells = []
        for g in test_groups:
            gaps = [np.mean([metrics[v, s][g, p][0] - metrics[v, s][train_group, p][0] for p in SHOWN]) for s in seeds]
            cells.append(t_interval(gaps).fmt())
        lines.append(f"| {v} | {len(seeds)} | " + " | ".join(cells) + " |")
    return lines


def _closed_loop_table(runs: dict, variants: list[str]) -> list[str]:
    lines = ["| variant | seeds | runs | emergency stops | completed runs | reward/s [95% CI] | "
             "reward/s minus flip [95% CI] | stop rate minus flip [95% CI] |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    rows = {v: [r for (vv, s), rs in runs.items() if vv == v for r in rs] for v in variants}
    for v in variants:
        if not rows[v]:
            continue
        rw = by_seed(rows[v], "reward_per_s")
        st = by_seed(rows[v], "left_lane")
        n = sum(len(x) for x in st.values())
        stops = int(sum(sum(x) for x in st.values()))
        dr = ds = ""
        if v != "flip" and rows["flip"]:
            dr = bootstrap_difference(rw, by_seed(rows["flip"], "reward_per_s")).fmt("+.3f")
            ds = bootstrap_difference(st, by_seed(rows["flip"], "left_lane")).fmt("+.2f")
        lines.append(f"| {v} | {len(rw)} | {n} | {stops} | {n - stops} | {hierarchical_bootstrap(rw).fmt()} | {dr} | {ds} |")
    return lines


def _plot(metrics: dict, variants: list[str], groups: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shown_groups = [g for g in groups if any((g, SHOWN[0]) in m for m in metrics.values())]
    preds = [p for p in next(iter(metrics.values())) if p[0] == shown_groups[0]]
    names = [p for _, p in preds]
    fig, axes = plt.subplots(1, len(shown_groups), figsize=(4.2 * len(shown_groups), 4.0), sharey=True)
    axes = np.atleast_1d(axes)
    x = np.arange(len(names))
    top = 0.0
    for ax, g in zip(axes, shown_groups):
        for i, v in enumerate(variants):
            seeds = sorted(s for (vv, s) in metrics if vv == v)
            if not seeds:
                continue
            ivs = [t_interval([metrics[v, s][g, p][0] for s in seeds]) for p in names]
            m = np.array([iv.mean for iv in ivs])
            top = max(top, float(m.max()))
            err = np.array([[iv.mean - iv.lo, iv.hi - iv.mean] for iv in ivs]).T
            err = np.nan_to_num(err)
            ax.errorbar(x + (i - 1.5) * 0.12, m, yerr=err, fmt="o-", ms=3, capsize=2, label=v.replace("_", " + "))
        ax.set_xticks(x, names, rotation=60, fontsize=8)
        ax.set_title(g, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(0.0, 1.6 * top)  # wide 3-seed t-intervals would flatten the means
    axes[0].set_ylabel("MAE against the Monte Carlo truth")
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle("GVF prediction error per horizon: mean over seeds, 95% t-intervals (clipped at the top)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def write_report(out: Path, report_dir: Path, variants: list[str], groups: dict) -> Path:
    metrics, demo, test = _collect(out, variants, groups)
    report_dir.mkdir(parents=True, exist_ok=True)
    with open(report_dir / "per_seed.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "seed", "group", "prediction", "mae", "corr"])
        for (v, s), m in sorted(metrics.items()):
            for (g, p), (mae, corr) in m.items():
                w.writerow([v, s, g, p, f"{mae:.6f}", f"{corr:.6f}"])
    if metrics:
        _plot(metrics, variants, groups, report_dir / "prediction_errors.png")
    seeds = sorted({s for (_, s) in metrics})
    lines = ["# Augmentation against the paper's flip: predictions on unseen roads (issue 17)", "",
             f"Seeds {seeds}; {len(metrics)} predictors checked. Generated by `python bench/augment_seeds.py --report`.", "",
             "## Prediction errors against the simulator's truth", "", *_prediction_tables(metrics, variants, groups),
             "## Training-to-test gap", "",
             "Mean over the six shown predictions of (MAE on the group) minus (MAE on the roads the data came from).", "",
             *_gap_table(metrics, variants, next(iter(groups)), [g for g in list(groups)[1:]]), "",
             "## Closed loop: the demo grid (rectangle_round, 0.4 m/s, CCW + CW, 90 s)", "",
             *_closed_loop_table(demo, variants), "",
             "## Closed loop: the test grid (3 test roads + 3 damaged, 0.4 and 0.25 m/s, CCW + CW, 300 s)", "",
             *_closed_loop_table(test, variants), ""]
    path = report_dir / "report.md"
    path.write_text("\n".join(lines))
    print(path.read_text())
    return path
