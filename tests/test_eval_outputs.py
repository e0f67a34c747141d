"""Evaluation outputs: CSV round trips, the paper-shaped Markdown tables, PNG figures, and the
``python -m gvfrl.evaluate`` Hydra app (config validation, end to end)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from gvfrl.evaluation.config import (EvaluateConfig, GridConfig, MPCPolicyConfig,
                                     PurePursuitPolicyConfig, register_eval_configs)
from gvfrl.evaluation.outputs import (SUMMARY_COLUMNS, read_summary_csv, read_trace_csv,
                                      write_results)
from gvfrl.evaluation.report import evaluate
from gvfrl.evaluation.runner import TRACE_COLUMNS, RunSpec, run_one
from gvfrl.evaluation.tables import (JERK_COLUMNS, PERFORMANCE_COLUMNS, emergency_table,
                                     jerk_table, performance_table)

ROOT = Path(__file__).resolve().parents[1]

PAPER_PERFORMANCE = ["Experiment", "Reward per second ↑", "Average speed ↑",
                     "Average off-center (normalized) ↓", "Average off-angle ↓", "Out of lane ↓"]
PAPER_JERK = ["Experiment", "First order speed jerk ↓", "Second order speed jerk ↓",
              "First order steering jerk ↓", "Second order steering jerk ↓"]


def _row(method, road, direction, speed, **metrics):
    base = {k: 0.0 for k in ("reward_per_s", "avg_speed", "avg_abs_alpha", "avg_abs_beta",
                             "near_out_of_lane", "jerk1_steer", "jerk2_steer", "jerk1_speed",
                             "jerk2_speed")}
    base.update(metrics)
    d = "-D" if road.endswith("-D") else ""
    exp = f"{method}-{speed:g}-{direction.upper()}{d}"
    return dict(base, run=f"{exp}__{road}", experiment=exp, method=method, road=road,
                base_road=road.removesuffix("-D"), damaged=bool(d), direction=direction,
                max_speed=speed, duration_s=300.0, left_lane=False, stop_time_s=None,
                distance_m=1.0)


def _header(table):
    return [c.strip() for c in table.splitlines()[0].strip("|").split("|")]


def test_tables_have_the_papers_columns_and_row_order():
    rows = [_row("MPC", "oval", "ccw", 0.4, reward_per_s=0.8928, near_out_of_lane=0.2275),
            _row("GVF-BCQ", "oval", "ccw", 0.25, reward_per_s=1.5112),
            _row("GVF-BCQ", "rectangle_round-D", "ccw", 0.4, reward_per_s=2.7407),
            _row("GVF-BCQ", "oval", "ccw", 0.4, reward_per_s=2.4046, near_out_of_lane=0.0145),
            _row("GVF-BCQ", "rectangle_round", "cw", 0.4, jerk2_steer=1.185),
            _row("GVF-BCQ", "rectangle_round", "ccw", 0.4, reward_per_s=2.6835)]
    perf = performance_table(rows, methods=["GVF-BCQ", "MPC"])
    assert _header(perf) == ["Road"] + PAPER_PERFORMANCE
    assert [c[0] for c in PERFORMANCE_COLUMNS] == PAPER_PERFORMANCE[1:]
    body = [[c.strip() for c in line.strip("|").split("|")] for line in perf.splitlines()[2:]]
    assert [b[1] for b in body] == ["GVF-BCQ-0.4-CCW", "GVF-BCQ-0.4-CCW-D", "GVF-BCQ-0.4-CW",
                                    "GVF-BCQ-0.4-CCW", "MPC-0.4-CCW", "GVF-BCQ-0.25-CCW"]
    assert [b[0] for b in body] == ["Rectangle shape", "", "", "Oval shape", "", ""]
    assert body[0][2] == "2.6835" and body[3][6] == "1.45%" and body[4][6] == "22.75%"
    jerk = jerk_table(rows, methods=["GVF-BCQ", "MPC"])
    assert _header(jerk) == ["Road"] + PAPER_JERK
    assert [c[0] for c in JERK_COLUMNS] == PAPER_JERK[1:]
    assert "| 1.1850 |" in jerk.splitlines()[4]
    assert "No run left the lane" in emergency_table(rows)
    rows[1].update(left_lane=True, stop_time_s=42.0)
    assert "| oval | GVF-BCQ-0.25-CCW | 42.0 |" in emergency_table(rows)


def test_trace_and_summary_round_trip(tmp_path):
    cfg = OmegaConf.structured(EvaluateConfig(policy=PurePursuitPolicyConfig(), progress=False))
    res = run_one(cfg, RunSpec("PP", "oval", "cw", 0.4, 3.0))
    rows = write_results(tmp_path, [res])
    tr = read_trace_csv(tmp_path / "runs" / "PP-0.4-CW__oval.csv")
    assert list(tr) == list(TRACE_COLUMNS)
    for k in TRACE_COLUMNS:
        np.testing.assert_allclose(tr[k], res.trace[k], rtol=1e-8, atol=1e-12)
    back = read_summary_csv(tmp_path / "summary.csv")
    assert len(back) == 1 and set(back[0]) == set(SUMMARY_COLUMNS)
    for k, v in rows[0].items():
        assert back[0][k] == (pytest.approx(v) if isinstance(v, float) else v), k
    with pytest.raises(ValueError, match="not an evaluation summary"):
        (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
        read_summary_csv(tmp_path / "bad.csv")


def test_evaluate_writes_tables_and_nontrivial_plots(tmp_path, monkeypatch):
    saved = _saved_figures(monkeypatch)
    cfg = OmegaConf.structured(EvaluateConfig(
        policy=PurePursuitPolicyConfig(), duration_s=20.0, workers=1, progress=False,
        grid=GridConfig(roads=["rectangle_round", "rectangle_round-D"], max_speeds=[0.4],
                        directions=["ccw"])))
    rows = evaluate(cfg, tmp_path)
    assert [r["experiment"] for r in rows] == ["PP-0.4-CCW", "PP-0.4-CCW-D"]
    md = (tmp_path / "tables.md").read_text()
    assert "| Rectangle shape | PP-0.4-CCW |" in md and "| PP-0.4-CCW-D |" in md
    for png in [tmp_path / "distributions_rectangle_round_ccw.png",
                tmp_path / "runs" / "PP-0.4-CCW__rectangle_round_trajectory.png",
                tmp_path / "runs" / "PP-0.4-CCW__rectangle_round-D_trajectory.png"]:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size > 5_000, png
    assert len(saved) == 3 and all(f["problems"] == [] for f in saved)


LONG_TITLE = ("GVF-BCQ-0.4-CCW-D on rectangle_round-D: reward/s 2.741, |α| 0.124, emergency stop "
              "at 21.5 s")


def _saved_figures(monkeypatch) -> list:
    """For every figure saved from now on, in order: its suptitle's text and bounding box,
    the figure's box (pixels) and :func:`layout_problems`, taken just after the save."""
    import matplotlib.figure
    from gvfrl.evaluation.figures import layout_problems
    saved, orig = [], matplotlib.figure.Figure.savefig

    def savefig(fig, *args, **kwargs):
        out = orig(fig, *args, **kwargs)
        t = fig._suptitle
        saved.append({"title": t.get_text(), "fig": fig.bbox.frozen(),
                      "box": t.get_window_extent(fig.canvas.get_renderer()),
                      "problems": layout_problems(fig, draw=False)})
        return out
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    return saved


def test_long_trajectory_title_lies_inside_the_figure(tmp_path, monkeypatch):
    from gvfrl.evaluation.plots import road_geometry, trajectory_figure
    centre, _, _ = road_geometry("rectangle_round-D")
    trace = {"x": centre[:40, 0], "y": centre[:40, 1], "alpha": np.linspace(0.0, 1.0, 40)}
    saved = _saved_figures(monkeypatch)
    trajectory_figure(trace, "rectangle_round-D", tmp_path / "t.png", LONG_TITLE, stopped=True)
    (fig,) = saved
    box, fbox = fig["box"], fig["fig"]
    assert fbox.x0 <= box.x0 and box.x1 <= fbox.x1 and fbox.y0 <= box.y0 and box.y1 <= fbox.y1
    assert fig["title"].replace("\n", " ") == LONG_TITLE  # wrapped, nothing dropped
    assert fig["problems"] == []


def test_layout_problems_finds_cut_titles_and_legends_over_data():
    import matplotlib.pyplot as plt
    from gvfrl.evaluation.figures import layout_problems, outside_legend, wrap_title
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [0, 1], label="data")
    ax.set_title("x" * 120)  # far wider than 4 inches
    ax.legend(loc="center")
    found = layout_problems(fig)
    assert len(found) == 2 and "extends outside the figure" in found[0] and "legend" in found[1]
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    ax.plot([0, 1], [0, 1], label="data")
    outside_legend(fig, [ax])
    fig.suptitle(wrap_title("word " * 30, 4, 11), fontsize=11)
    assert layout_problems(fig) == []
    plt.close(fig)
    assert all(len(line) <= 42 for line in wrap_title("word " * 30, 4, 11).split("\n"))


def _compose(overrides):
    register_eval_configs()
    with initialize_config_dir(version_base="1.3", config_dir=str(ROOT / "conf")):
        return compose("evaluate", overrides=overrides)


def test_config_groups_compose_to_their_schemas():
    cfg = _compose(["policy=mpc"])
    obj = OmegaConf.to_object(cfg)
    assert isinstance(obj, EvaluateConfig) and isinstance(obj.policy, MPCPolicyConfig)
    assert obj.policy.localization.bias_std == pytest.approx(0.025)
    assert obj.policy.localization.latency_s == [0.1, 0.3] and not obj.policy.calibrate_slip
    ideal = OmegaConf.to_object(_compose(["policy=mpc_ideal"])).policy
    assert ideal.calibrate_slip and ideal.localization.update_interval_s is None
    assert obj.grid.max_speeds == [0.4, 0.25] and obj.duration_s == 300.0
    assert obj.env.road == "rectangle_round"
    assert _compose(["policy=checkpoint", "policy.path=x.pt"]).policy.label == "GVF-BCQ"


@pytest.mark.parametrize("override,field", [
    ("policy.lookahed=0.3", "policy.lookahed"),
    ("duration_s=abc", "duration_s"),
    ("env.max_sped=1", "env.max_sped"),
    ("workers=two", "workers"),
])
def test_wrong_config_values_fail_naming_the_field(override, field):
    with pytest.raises(ConfigCompositionException, match=field.replace(".", r"\.")):
        _compose([override])


def test_evaluate_app_end_to_end(tmp_path):
    out = tmp_path / "ev"
    r = subprocess.run([sys.executable, "-m", "gvfrl.evaluate", f"out_dir={out}",
                        "duration_s=4", "grid.roads=[oval]", "grid.max_speeds=[0.25]",
                        "workers=1", "progress=false", "plots=false",
                        f"hydra.run.dir={tmp_path / 'hydra'}"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "2 runs, 0 emergency stops" in r.stdout
    rows = read_summary_csv(out / "summary.csv")
    assert sorted(x["experiment"] for x in rows) == ["PP-0.25-CCW", "PP-0.25-CW"]
    bad = subprocess.run([sys.executable, "-m", "gvfrl.evaluate", "grid.roads=[moon]",
                          f"out_dir={out}", f"hydra.run.dir={tmp_path / 'hydra'}"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert bad.returncode != 0 and "grid.roads" in bad.stderr and "moon" in bad.stderr


def test_method_summary_table_means_and_stops():
    from gvfrl.evaluation.tables import method_summary_table
    base = dict(method="GVF-BCQ", max_speed=0.4, damaged=False, avg_abs_alpha=0.1,
                near_out_of_lane=0.0, jerk1_steer=0.02)
    rows = [dict(base, reward_per_s=2.0, left_lane=False),
            dict(base, reward_per_s=3.0, left_lane=True, avg_abs_alpha=0.3, near_out_of_lane=0.1),
            dict(base, damaged=True, reward_per_s=1.0, left_lane=False)]
    lines = method_summary_table(rows).splitlines()
    assert lines[2] == "| GVF-BCQ | 0.4 | intact | 2 | 1 | 2.500 | 0.200 | 5.0% | 0.0200 |"
    assert lines[3] == "| GVF-BCQ | 0.4 | damaged | 1 | 0 | 1.000 | 0.100 | 0.0% | 0.0200 |"
