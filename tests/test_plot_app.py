"""``python -m gvfrl.plot``: CSVLogger curves, multirun mean +- std, the ddpg_plots hook and
evaluation redraws."""

import csv
import sys
import types

import numpy as np
import pytest
from omegaconf import OmegaConf
from torchrl.record.loggers import CSVLogger

from gvfrl import plot
from gvfrl.evaluation import curves
from gvfrl.evaluation.config import EvaluateConfig, GridConfig, PurePursuitPolicyConfig
from gvfrl.evaluation.report import evaluate


def _log(log_dir, exp, scalars: dict):
    logger = CSVLogger(exp_name=exp, log_dir=str(log_dir))
    for name, (steps, values) in scalars.items():
        for s, v in zip(steps, values):
            logger.log_scalar(name, float(v), step=int(s))
    for f in logger.experiment.files.values():
        f.close()
    return log_dir / exp / "scalars"


def test_ema_smoothing_values():
    np.testing.assert_allclose(curves.ema_smooth([3.0, 3.0, 3.0]), [3.0, 3.0, 3.0])
    # w = 0.5: m1 = 0.5*0 -> 0 / 0.5 = 0; m2 = 0.25*0 + 0.5*1 = 0.5 -> 0.5 / 0.75
    np.testing.assert_allclose(curves.ema_smooth([0.0, 1.0], 0.5), [0.0, 2 / 3])
    np.testing.assert_allclose(curves.ema_smooth([1.0, 5.0], 0.0), [1.0, 5.0])
    with pytest.raises(ValueError, match="smoothing"):
        curves.ema_smooth([1.0], 1.0)


def test_csvlogger_folder_gets_every_curve(tmp_path):
    steps = np.arange(0, 200, 10)
    sd = _log(tmp_path / "logs", "gvf_run", {
        "gvf/td_loss_alpha": (steps, np.exp(-steps / 50.0)),
        "behavior_loss": (steps, 0.69 - steps / 1000.0),
        "mean_rho": (steps, 1.0 + 0.1 * np.sin(steps)),
        "buffer_size": (steps, np.minimum(steps * 100, 12000)),
    })
    s, v = curves.read_scalar_csv(sd / "behavior_loss.csv")
    np.testing.assert_array_equal(s, steps)
    np.testing.assert_allclose(v, 0.69 - steps / 1000.0)
    assert curves.buffer_full_step(curves.load_scalars(sd)) == 120.0
    assert plot.main([str(tmp_path)]) == 0
    for name in ("gvf/td_loss_alpha", "behavior_loss", "mean_rho", "buffer_size"):
        png = sd / f"{name}.png"
        assert png.stat().st_size > 5_000, png
    assert (sd.parent / "curves.png").stat().st_size > 5_000


def test_bad_scalar_file_names_file_and_line(tmp_path):
    p = tmp_path / "scalars" / "x.csv"
    p.parent.mkdir()
    p.write_text("0,1.0\n1,oops\n")
    with pytest.raises(ValueError, match=r"x\.csv:2"):
        curves.read_scalar_csv(p)


def _multirun(root):
    """lr=0.1 with seeds 0,1,2 and lr=0.01 with seeds 0,1; value = lr*step + seed."""
    i = 0
    for lr, seeds in ((0.1, (0, 1, 2)), (0.01, (0, 1))):
        for seed in seeds:
            run = root / str(i)
            (run / ".hydra").mkdir(parents=True)
            (run / ".hydra" / "overrides.yaml").write_text(f"- lr={lr}\n- seed={seed}\n")
            steps = np.arange(0, 5) if seed != 2 else np.arange(0, 4)  # seed 2 stops early
            _log(run, "exp", {"loss": (steps, lr * steps + seed)})
            i += 1
    return root


def test_multirun_mean_and_std_over_seeds(tmp_path):
    root = _multirun(tmp_path / "multirun")
    assert curves.is_multirun(root)
    assert curves.group_key(["seed=3", "lr=0.1", "+env.seed=4"]) == "lr=0.1"
    agg = curves.aggregate_multirun(root)["loss"]
    a = agg["lr=0.1"]
    np.testing.assert_array_equal(a["step"], [0, 1, 2, 3])  # steps every seed logged
    np.testing.assert_allclose(a["mean"], 0.1 * np.arange(4) + 1.0)  # seeds 0,1,2 -> +1
    np.testing.assert_allclose(a["std"], np.full(4, np.sqrt(2 / 3)))  # std of {0,1,2}
    assert a["n"] == 3
    b = agg["lr=0.01"]
    np.testing.assert_allclose(b["mean"], 0.01 * np.arange(5) + 0.5)
    np.testing.assert_allclose(b["std"], np.full(5, 0.5))
    assert plot.main([str(root)]) == 0
    with (root / "aggregate" / "loss.csv").open() as f:
        rows = list(csv.DictReader(f))
    r = [x for x in rows if x["group"] == "lr=0.1" and x["step"] == "2"][0]
    assert float(r["mean"]) == pytest.approx(1.2) and float(r["std"]) == pytest.approx(
        np.sqrt(2 / 3)) and r["n"] == "3"
    assert (root / "aggregate" / "loss.png").stat().st_size > 5_000


def test_ddpg_plots_hook_called_when_present(tmp_path, monkeypatch):
    root = _multirun(tmp_path / "mr")
    calls = []
    fake = types.ModuleType("gvfrl.agents.ddpg_plots")
    fake.plot_multirun = lambda d, o: calls.append(("multirun", d, o)) or []
    fake.plot_lane_traces = lambda d, o: calls.append(("lanes", d, o)) or []
    monkeypatch.setitem(sys.modules, "gvfrl.agents.ddpg_plots", fake)
    plot.plot_folder(root, log=lambda *a: None)
    assert ("multirun", root, root / "aggregate") in calls
    assert sorted(c[1].name for c in calls if c[0] == "lanes") == ["0", "1", "2", "3", "4"]

    def broken(d, o):
        raise RuntimeError("boom")
    fake.plot_multirun = broken
    msgs = []
    plot.plot_folder(root, log=msgs.append)  # tolerated, reported
    assert any("boom" in m for m in msgs)


def test_plot_app_without_ddpg_plots_module(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "gvfrl.agents.ddpg_plots", None)  # import -> error
    root = _multirun(tmp_path / "mr")
    assert plot._ddpg_plots() is None
    assert plot.main([str(root)]) == 0


def test_plot_app_redraws_and_combines_evaluations(tmp_path):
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


def test_plot_app_refuses_missing_or_empty_folders(tmp_path, capsys):
    assert plot.main([str(tmp_path / "nope")]) == 2
    (tmp_path / "empty").mkdir()
    assert plot.main([str(tmp_path / "empty")]) == 2
    assert "nothing to plot" in capsys.readouterr().err
