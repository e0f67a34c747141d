"""``python -m gvfrl.plot``: the figure set of a run and of a sweep, the values it plots (mean
+- std against a hand computation), index.md, per-scalar PNGs behind an option, evaluation
redraws, and the layout of every figure (nothing cut at an edge, no legend over data)."""

import csv
import json
from pathlib import Path

import matplotlib.figure
import numpy as np
import pytest
from omegaconf import OmegaConf
from torchrl.record.loggers import CSVLogger

from gvfrl import plot
from gvfrl.evaluation import curves
from gvfrl.evaluation.config import EvaluateConfig, GridConfig, PurePursuitPolicyConfig
from gvfrl.evaluation.figures import layout_problems
from gvfrl.evaluation.report import evaluate


def _log(log_dir, exp, scalars: dict):
    logger = CSVLogger(exp_name=exp, log_dir=str(log_dir))
    for name, (steps, values) in scalars.items():
        for s, v in zip(steps, values):
            logger.log_scalar(name, float(v), step=int(s))
    for f in logger.experiment.files.values():
        f.close()
    return log_dir / exp / "scalars"


class FigureRecorder:
    """Records every figure saved (through ``Figure.savefig``): its panels, their lines and
    +-std bands, and :func:`layout_problems`."""

    def __init__(self):
        self.figs: dict[Path, dict] = {}
        self._orig = matplotlib.figure.Figure.savefig
        recorder = self

        def savefig(fig, fname, *args, **kwargs):
            out = recorder._orig(fig, fname, *args, **kwargs)
            recorder.figs[Path(fname)] = recorder._describe(fig)
            return out
        self.savefig = savefig

    @staticmethod
    def _describe(fig) -> dict:
        problems = layout_problems(fig, draw=False)  # laid out by savefig
        panels, n = {}, 0
        for ax in fig.axes:
            if not ax.axison or ax.get_label() == "<colorbar>":
                continue
            lines = [(ln.get_label(), matplotlib.colors.to_hex(ln.get_color()),
                      np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float))
                     for ln in ax.get_lines()]
            bands = [(matplotlib.colors.to_hex(c.get_facecolor()[0]), c.get_paths()[0].vertices)
                     for c in ax.collections if len(c.get_paths()) and len(c.get_facecolor())]
            panels[ax.get_title()] = {"lines": lines, "bands": bands, "xlabel": ax.get_xlabel()}
            n += 1
        return {"panels": panels, "n_panels": n, "problems": problems,
                "suptitle": fig._suptitle.get_text() if fig._suptitle else ""}


@pytest.fixture
def recorder(monkeypatch):
    rec = FigureRecorder()
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", rec.savefig)
    return rec


def _line(panel: dict, label: str):
    (found,) = [ln for ln in panel["lines"] if ln[0] == label]
    return found


def _band(panel: dict, color: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) edge of the fill_between band of ``color`` at each ``x``."""
    (verts,) = [v for c, v in panel["bands"] if c == color]
    lo = np.array([verts[np.isclose(verts[:, 0], xi), 1].min() for xi in x])
    hi = np.array([verts[np.isclose(verts[:, 0], xi), 1].max() for xi in x])
    return lo, hi


# ---------------------------------------------------------------------------- names -> panels
def test_ema_smoothing_values():
    np.testing.assert_allclose(curves.ema_smooth([3.0, 3.0, 3.0]), [3.0, 3.0, 3.0])
    # w = 0.5: m1 = 0.5*0 -> 0 / 0.5 = 0; m2 = 0.25*0 + 0.5*1 = 0.5 -> 0.5 / 0.75
    np.testing.assert_allclose(curves.ema_smooth([0.0, 1.0], 0.5), [0.0, 2 / 3])
    np.testing.assert_allclose(curves.ema_smooth([1.0, 5.0], 0.0), [1.0, 5.0])
    with pytest.raises(ValueError, match="smoothing"):
        curves.ema_smooth([1.0], 1.0)


def test_bad_scalar_file_names_file_and_line(tmp_path):
    p = tmp_path / "scalars" / "x.csv"
    p.parent.mkdir()
    p.write_text("0,1.0\n1,oops\n")
    with pytest.raises(ValueError, match=r"x\.csv:2"):
        curves.read_scalar_csv(p)


def test_training_panels_and_evaluation_metrics():
    names = ["rho_bar", "td_error_beta@0", "loss_gvf", "buffer_size", "td_error_alpha@0.5",
             "behavior_accuracy", "loss_behavior", "eval_return_mean"]
    panels = curves.training_panels(names)
    assert [p[1] for p in panels] == [["loss_gvf"], ["td_error_alpha@0.5", "td_error_beta@0"],
                                      ["behavior_accuracy"], ["loss_behavior"], ["rho_bar"],
                                      ["buffer_size"]]
    assert panels[1][0] == "mean squared TD error per GVF"
    assert panels[4][0] == "mean importance ratio ρ̄\nrho_bar"
    ev = curves.evaluation_metrics([
        "eval_mean_abs_alpha_evo-2-r", "eval_mean_abs_alpha_mean", "eval_mean_abs_beta_mean",
        "eval_return_mean", "eval_return_std_mean", "eval_return_std_dirt-4", "eval_extra",
        "train_q_value", "eval_mean_abs_beta_a-speedway"])
    assert ev == {"mean_abs_alpha": {"evo-2-r": "eval_mean_abs_alpha_evo-2-r",
                                     "mean": "eval_mean_abs_alpha_mean"},
                  "mean_abs_beta": {"mean": "eval_mean_abs_beta_mean",
                                    "a-speedway": "eval_mean_abs_beta_a-speedway"},
                  "return": {"mean": "eval_return_mean"},
                  "extra": {"": "eval_extra"},
                  "return_std": {"dirt-4": "eval_return_std_dirt-4",
                                 "mean": "eval_return_std_mean"}}
    assert list(ev)[:3] == ["mean_abs_alpha", "mean_abs_beta", "return"]  # the paper's order


# ---------------------------------------------------------------------------- a TORCS sweep
STEPS = np.array([0, 10, 20])
#: (agent, seed) -> {scalar: values at STEPS}; two seeds of gvf_ddpg, one of ddpg_lowdim
VALUES = {
    ("gvf_ddpg", 0): {"eval_episode_length_dirt-4": [10, 20, 40], "eval_episode_length_spring": [5, 5, 5],
                      "eval_episode_length_mean": [7.5, 12.5, 22.5], "train_q_value": [0.0, 1.0, 2.0],
                      "train_td_error_mean": [0.4, 0.2, 0.1], "train_td_error_alpha@0": [0.5, 0.3, 0.2],
                      "train_loss_behavior": [0.7, 0.6, 0.5], "train_rho_bar": [2.0, 1.5, 1.2],
                      "eval_mean_abs_alpha_dirt-4": [0.3, 0.2, 0.1], "eval_mean_abs_alpha_spring": [0.3, 0.3, 0.3],
                      "eval_mean_abs_alpha_mean": [0.3, 0.25, 0.2]},
    ("gvf_ddpg", 1): {"eval_episode_length_dirt-4": [30, 20, 60], "eval_episode_length_spring": [5, 15, 5],
                      "eval_episode_length_mean": [17.5, 17.5, 32.5], "train_q_value": [0.0, 3.0, 2.0],
                      "train_td_error_mean": [0.6, 0.2, 0.3], "train_td_error_alpha@0": [0.7, 0.3, 0.4],
                      "train_loss_behavior": [0.7, 0.4, 0.3], "train_rho_bar": [2.0, 1.7, 1.4],
                      "eval_mean_abs_alpha_dirt-4": [0.3, 0.4, 0.3], "eval_mean_abs_alpha_spring": [0.1, 0.3, 0.3],
                      "eval_mean_abs_alpha_mean": [0.2, 0.35, 0.3]},
    ("ddpg_lowdim", 0): {"eval_episode_length_dirt-4": [10, 10, 10], "eval_episode_length_spring": [4, 8, 12],
                         "eval_episode_length_mean": [7, 9, 11], "train_q_value": [1.0, 1.0, 1.0],
                         "eval_mean_abs_alpha_dirt-4": [0.5, 0.5, 0.5], "eval_mean_abs_alpha_spring": [0.5, 0.5, 0.5],
                         "eval_mean_abs_alpha_mean": [0.5, 0.5, 0.5]},
}


def _torcs_sweep(root: Path) -> Path:
    """A Hydra-multirun-shaped folder of three TORCS-like run directories (see VALUES)."""
    for job, ((agent, seed), scalars) in enumerate(VALUES.items()):
        run = root / str(job)
        (run / ".hydra").mkdir(parents=True)
        (run / ".hydra" / "overrides.yaml").write_text(f"- algo={agent}\n- seed={seed}\n")
        (run / "run_info.json").write_text(json.dumps({"name": agent, "seed": seed}))
        _log(run, "ddpg", {k: (STEPS, v) for k, v in scalars.items()})
        with (run / "lane_traces.csv").open("w") as f:
            f.write("road,alpha,speed_cmd\n" + "".join(f"{r},{0.1 * i * (seed + 1)},0.5\n" for r in ("dirt-4", "spring")
                                                       for i in range(5)))
    return root


SWEEP_PNGS = {f"figures/{s}.png" for s in ("fig23_learning_curves", "fig24_episode_length",
                                           "fig25_lane_centeredness", "fig28_lane_traces")}
RUN_PNGS = {f"{j}/ddpg/{f}" for j in range(3) for f in ("training.png", "evaluation.png")}


@pytest.fixture(scope="module")
def torcs_sweep(tmp_path_factory):
    """The sweep, plotted once: (root, recorder, stdout of the app)."""
    root = _torcs_sweep(tmp_path_factory.mktemp("torcs") / "multirun")
    rec = FigureRecorder()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(matplotlib.figure.Figure, "savefig", rec.savefig)
        assert plot.main([str(root)]) == 0
    return root, rec


@pytest.mark.slow
def test_torcs_sweep_figure_set_panels_and_index(torcs_sweep):
    root, rec = torcs_sweep
    pngs = {p.relative_to(root).as_posix() for p in root.rglob("*.png")}
    assert pngs == SWEEP_PNGS | RUN_PNGS  # no per-scalar PNGs, no empty fig26/fig27
    assert {p.relative_to(root).as_posix() for p in rec.figs} == pngs
    n_panels = {p.relative_to(root).as_posix(): f["n_panels"] for p, f in rec.figs.items()}
    assert n_panels["figures/fig23_learning_curves.png"] == 3  # (a) critic (b) predictors (c) behavior
    assert n_panels["figures/fig24_episode_length.png"] == 3  # dirt-4, spring, their mean
    assert n_panels["figures/fig28_lane_traces.png"] == 2
    # gvf_ddpg: TD errors (2 in one panel), behavior loss, rho_bar, Q; lowdim: Q only
    assert n_panels["0/ddpg/training.png"] == 4 and n_panels["2/ddpg/training.png"] == 1
    assert n_panels["0/ddpg/evaluation.png"] == 2  # episode length, mean |alpha|
    assert list(rec.figs[root / "0/ddpg/training.png"]["panels"])[0] == "mean squared TD error per GVF"
    for path, fig in rec.figs.items():
        assert fig["problems"] == [], path
    index = (root / "index.md").read_text().splitlines()
    links = [ln for ln in index if ln.startswith("- [")]
    assert len(links) == len(pngs) + 2  # + final_table.md, runs.md
    runs = (root / "figures" / "runs.md").read_text()
    assert "| gvf_ddpg | 1 | 20 | no | - |" in runs and runs.count("| no |") == 3  # none finished
    assert ("- [figures/fig24_episode_length.png](figures/fig24_episode_length.png): Fig. 24: "
            "mean episode length on the test tracks during training") in links
    assert ("- [0/ddpg/training.png](0/ddpg/training.png): run 0 (algo=gvf_ddpg, seed=0), ddpg: "
            "training curves") in links
    assert ("- [2/ddpg/evaluation.png](2/ddpg/evaluation.png): run 2 (algo=ddpg_lowdim, seed=0), "
            "ddpg: evaluation on the test tracks during training") in links
    assert index.index("## Sweeps (mean ± std over seeds)") < index.index("## Runs")


@pytest.mark.slow
def test_torcs_sweep_plots_mean_and_std_over_seeds(torcs_sweep):
    root, rec = torcs_sweep
    fig24 = rec.figs[root / "figures/fig24_episode_length.png"]["panels"]
    for agent, track, seeds in (("gvf_ddpg", "dirt-4", (0, 1)), ("gvf_ddpg", "spring", (0, 1)),
                                ("ddpg_lowdim", "dirt-4", (0,))):
        vals = np.array([VALUES[(agent, s)][f"eval_episode_length_{track}"] for s in seeds], float)
        mean, std = vals.mean(0), (vals.max(0) - vals.min(0)) / 2  # ddof = 0 over <= 2 seeds
        _, color, x, y = _line(fig24[track], f"{agent} (n={len(seeds)})")
        np.testing.assert_array_equal(x, STEPS)
        np.testing.assert_allclose(y, mean)
        lo, hi = _band(fig24[track], color, STEPS)
        np.testing.assert_allclose(lo, mean - std)
        np.testing.assert_allclose(hi, mean + std)
    # gvf_ddpg dirt-4 by hand: seeds [10, 20, 40], [30, 20, 60] -> mean [20, 20, 50], std [10, 0, 10]
    np.testing.assert_allclose(_line(fig24["dirt-4"], "gvf_ddpg (n=2)")[3], [20, 20, 50])
    fig23 = rec.figs[root / "figures/fig23_learning_curves.png"]["panels"]
    assert [ln[0] for ln in fig23["(b) predictors"]["lines"]] == ["gvf_ddpg (n=2)"]
    np.testing.assert_allclose(_line(fig23["(a) critic"], "gvf_ddpg (n=2)")[3], [0.0, 2.0, 2.0])
    table = (root / "figures" / "final_table.md").read_text()
    assert "| gvf_ddpg | 2 | 20 | 27.5 ± 5 | 0.25 ± 0.05 |" in table  # last eval: means of the tracks


def test_per_scalar_pngs_only_on_request(tmp_path):
    run = tmp_path / "run"
    sd = _log(run, "gvf", {"loss_gvf": ([1, 2, 3], [3.0, 2.0, 1.0]), "rho_bar": ([1, 2], [1.0, 1.1]),
                           "nested/x": ([1, 2], [0.0, 1.0])})
    assert plot.main([str(run)]) == 0
    assert sorted(p.relative_to(run).as_posix() for p in run.rglob("*.png")) == ["gvf/training.png"]
    assert plot.main([str(run), "--per-scalar"]) == 0
    assert sorted(p.relative_to(sd).as_posix() for p in sd.rglob("*.png")) == [
        "loss_gvf.png", "nested/x.png", "rho_bar.png"]
    lines = (run / "index.md").read_text().splitlines()
    assert "- [gvf/scalars/](gvf/scalars/): 2 per-scalar PNGs" in lines
    assert "- [gvf/scalars/nested/](gvf/scalars/nested/): 1 per-scalar PNGs" in lines
    assert not any("loss_gvf.png" in ln for ln in lines)


# ---------------------------------------------------------------------------- other sweeps, runs
def _multirun(root):
    """lr=0.1 with seeds 0,1,2 and lr=0.01 with seeds 0,1; value = lr*step + seed."""
    i = 0
    for lr, seeds in ((0.1, (0, 1, 2)), (0.01, (0, 1))):
        for seed in seeds:
            run = root / str(i)
            (run / ".hydra").mkdir(parents=True)
            (run / ".hydra" / "overrides.yaml").write_text(f"- lr={lr}\n- seed={seed}\n")
            steps = np.arange(0, 5) if seed != 2 else np.arange(0, 4)  # seed 2 stops early
            _log(run, "gvf", {"loss_gvf": (steps, lr * steps + seed),
                              "rho_bar": (steps, np.full(len(steps), 1.0 + seed))})
            i += 1
    return root


def test_multirun_mean_and_std_over_seeds(tmp_path, recorder):
    root = _multirun(tmp_path / "multirun")
    assert curves.is_multirun(root)
    assert curves.group_key(["seed=3", "lr=0.1", "+env.seed=4"]) == "lr=0.1"
    agg = curves.aggregate_multirun(root)["loss_gvf"]
    a = agg["lr=0.1"]
    np.testing.assert_array_equal(a["step"], [0, 1, 2, 3])  # steps every seed logged
    np.testing.assert_allclose(a["mean"], 0.1 * np.arange(4) + 1.0)  # seeds 0,1,2 -> +1
    np.testing.assert_allclose(a["std"], np.full(4, np.sqrt(2 / 3)))  # std of {0,1,2}
    assert a["n"] == 3
    b = agg["lr=0.01"]
    np.testing.assert_allclose(b["mean"], 0.01 * np.arange(5) + 0.5)
    np.testing.assert_allclose(b["std"], np.full(5, 0.5))
    assert plot.main([str(root)]) == 0
    with (root / "aggregate" / "aggregate.csv").open() as f:
        rows = list(csv.DictReader(f))
    r = [x for x in rows if x["scalar"] == "loss_gvf" and x["group"] == "lr=0.1" and x["step"] == "2"][0]
    assert float(r["mean"]) == pytest.approx(1.2) and float(r["std"]) == pytest.approx(
        np.sqrt(2 / 3)) and r["n"] == "3"
    assert len(rows) == 2 * (4 + 5)  # two scalars x (4 + 5 common steps)
    sweep = recorder.figs[root / "aggregate" / "sweep.png"]
    assert list(sweep["panels"]) == ["GVF loss (sum of TD losses)\nloss_gvf",
                                          "mean importance ratio ρ̄\nrho_bar"]
    panel = sweep["panels"]["GVF loss (sum of TD losses)\nloss_gvf"]
    _, color, x, y = _line(panel, "lr=0.1 (n=3)")
    np.testing.assert_allclose(y, 0.1 * x + 1.0)
    lo, hi = _band(panel, color, x)
    np.testing.assert_allclose(hi - lo, 2 * np.sqrt(2 / 3) * np.ones(4))
    assert sorted(p.name for p in (root / "aggregate").iterdir()) == ["aggregate.csv", "sweep.png"]
    assert all(f["problems"] == [] for f in recorder.figs.values())


def test_gvf_bcq_run_gets_one_training_figure_per_learner(tmp_path, recorder):
    steps = np.arange(10, 210, 10)
    run = tmp_path / "train"
    _log(run, "gvf", {"td_error_alpha@0.5": (steps, np.exp(-steps / 50.0)),
                      "td_error_beta@0.9": (steps, 0.5 * np.exp(-steps / 50.0)),
                      "loss_behavior": (steps, 0.69 - steps / 1000.0),
                      "rho_bar": (steps, 1.0 + 0.1 * np.sin(steps)),
                      "buffer_size": (steps, np.minimum(steps * 100, 12000))})
    _log(run, "bcq", {"loss_vae": (steps, 1 / steps), "loss_qvalue": (steps, 2 / steps)})
    assert curves.buffer_full_step(curves.load_scalars(run / "gvf" / "scalars")) == 120.0
    assert plot.main([str(run)]) == 0
    assert sorted(p.relative_to(run).as_posix() for p in run.rglob("*.png")) == [
        "bcq/training.png", "gvf/training.png"]
    gvf = recorder.figs[run / "gvf" / "training.png"]
    assert len(gvf["panels"]) == 4  # TD errors (2 GVFs), behavior loss, rho_bar, buffer size
    td = gvf["panels"]["mean squared TD error per GVF"]
    assert {ln[0] for ln in td["lines"]} >= {"GVF alpha@0.5", "GVF beta@0.9"}
    full = [ln for ln in td["lines"] if ln[1] == "#ff0000"]  # the buffer-full marker
    assert len(full) == 1 and np.all(full[0][2] == 120.0)
    assert td["xlabel"] == "GVF update step"
    assert len(recorder.figs[run / "bcq" / "training.png"]["panels"]) == 2
    assert all(f["problems"] == [] for f in recorder.figs.values())


def test_plot_app_redraws_and_combines_evaluations(tmp_path, recorder):
    folders = []
    for label, lookahead in (("PP", 0.35), ("PP-long", 0.6)):
        cfg = OmegaConf.structured(EvaluateConfig(
            policy=PurePursuitPolicyConfig(label=label, lookahead=lookahead), duration_s=6.0,
            workers=1, progress=False, plots=False,
            grid=GridConfig(roads=["oval"], max_speeds=[0.4], directions=["ccw"])))
        evaluate(cfg, tmp_path / label)
        folders.append(tmp_path / label)
    assert not (tmp_path / "PP" / "distributions_oval_ccw.png").exists()
    assert plot.main([str(tmp_path)]) == 0
    for f, name in zip(folders, ("PP", "PP-long")):
        assert (f / "distributions_oval_ccw.png").stat().st_size > 5_000
        assert (f / "runs" / f"{name}-0.4-CCW__oval_trajectory.png").stat().st_size > 5_000
    md = (tmp_path / "tables.md").read_text()  # combined: both methods
    assert "| Oval shape | PP-0.4-CCW |" in md and "|  | PP-long-0.4-CCW |" in md
    assert (tmp_path / "distributions_oval_ccw.png").stat().st_size > 5_000
    dist = recorder.figs[tmp_path / "distributions_oval_ccw.png"]
    assert dist["n_panels"] == 2 * 5  # two runs x (alpha, beta, speed, two actions)
    assert all(f["problems"] == [] for f in recorder.figs.values())
    links = [ln for ln in (tmp_path / "index.md").read_text().splitlines() if ln.startswith("- [")]
    assert len(links) == 3 * 2 + 2  # tables.md + distributions in 3 folders, 2 trajectories
    assert ("- [PP/runs/PP-0.4-CCW__oval_trajectory.png](PP/runs/PP-0.4-CCW__oval_trajectory.png): "
            "trajectory of PP-0.4-CCW__oval") in links


def test_plot_app_refuses_missing_or_empty_folders(tmp_path, capsys):
    assert plot.main([str(tmp_path / "nope")]) == 2
    (tmp_path / "empty").mkdir()
    assert plot.main([str(tmp_path / "empty")]) == 2
    assert "nothing to plot" in capsys.readouterr().err
    assert not (tmp_path / "empty" / "index.md").exists()


def test_torcs_tables_from_finished_runs_only(tmp_path):
    """``tables_finished_only``: the curves keep every run, the final tables only the finished
    (summary.json) ones, and runs.md says which."""
    from gvfrl.evaluation.torcs_plots import plot_multirun
    root = _torcs_sweep(tmp_path / "multirun")
    (root / "0" / "summary.json").write_text(json.dumps({"wall_s": 600.0}))  # gvf_ddpg seed 0
    rec = FigureRecorder()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(matplotlib.figure.Figure, "savefig", rec.savefig)
        plot_multirun(root, tmp_path / "out", tables_finished_only=True)
    table = (tmp_path / "out" / "final_table.md").read_text()
    assert "| gvf_ddpg | 1 | 20 | 22.5 ± 0 |" in table and "ddpg_lowdim" not in table
    fig24 = rec.figs[tmp_path / "out" / "fig24_episode_length.png"]["panels"]
    assert _line(fig24["dirt-4"], "gvf_ddpg (n=2)") and _line(fig24["dirt-4"], "ddpg_lowdim (n=1)")
    runs = (tmp_path / "out" / "runs.md").read_text()
    assert "| gvf_ddpg | 0 | 20 | yes | 10 |" in runs and "| ddpg_lowdim | 0 | 20 | no | - |" in runs
