"""Confidence intervals over seeds and the verdicts (gvfrl.evaluation.statistics), against
answers worked out by hand."""

import math

import numpy as np
import pytest

from gvfrl.evaluation.seed_report import findings, seed_report
from gvfrl.evaluation.statistics import (Interval, bootstrap_difference, equivalence_verdict,
                                         hierarchical_bootstrap, paired_t_interval, t_interval, verdict)


def test_t_interval_of_1_2_3():
    # mean 2, sd 1, n 3: half width t_{0.975, 2} / sqrt(3) = 4.302653 / 1.732051 = 2.484138
    iv = t_interval([1.0, 2.0, 3.0])
    assert iv.mean == pytest.approx(2.0)
    assert iv.hi - iv.mean == pytest.approx(2.484138, abs=1e-5)
    assert iv.mean - iv.lo == pytest.approx(2.484138, abs=1e-5)
    assert iv.n == 3
    one = t_interval([5.0])
    assert one.mean == 5.0 and math.isnan(one.lo) and math.isnan(one.hi)


def test_paired_t_interval_uses_the_pairs():
    # a - b = [1, 1, 1]: zero spread, so the interval is the point 1 (unpaired it would be wide)
    iv = paired_t_interval([3.0, 10.0, -4.0], [2.0, 9.0, -5.0])
    assert (iv.mean, iv.lo, iv.hi) == pytest.approx((1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="pair them by seed"):
        paired_t_interval([1.0, 2.0], [1.0])


def test_hierarchical_bootstrap_resamples_seeds():
    # two seeds, runs constant within each (0 and 10): a resample's mean is 0, 5 or 10 with
    # probability 1/4, 1/2, 1/4, so the 95% percentile interval is [0, 10]
    iv = hierarchical_bootstrap({0: [0.0] * 5, 1: [10.0] * 5}, n_boot=4000)
    assert iv.mean == pytest.approx(5.0)
    assert (iv.lo, iv.hi) == (0.0, 10.0)
    assert iv.n == 2


def test_hierarchical_bootstrap_resamples_runs_within_a_seed():
    # one seed with runs 0 and 1: the resampled mean is 0, 0.5 or 1 (1/4, 1/2, 1/4)
    iv = hierarchical_bootstrap({0: [0.0, 1.0]}, n_boot=4000)
    assert (iv.lo, iv.hi) == (0.0, 1.0)
    # and the spread of the resampled means matches the analytic 1/(2 sqrt 2) for a 2-seed case
    # with 1 run each of values 0 and 1 (mean of 2 Bernoulli(1/2) draws: sd = 0.3536)
    rng = np.random.default_rng(0)
    from gvfrl.evaluation.statistics import _resampled_means
    means = _resampled_means([np.array([0.0]), np.array([1.0])], 20000, rng)
    assert means.std() == pytest.approx(1 / (2 * math.sqrt(2)), abs=0.01)


def test_constant_runs_give_a_point_and_the_difference_is_exact():
    a = {0: [3.0, 3.0], 1: [3.0]}
    b = {None: [1.0, 1.0, 1.0]}
    iv = bootstrap_difference(a, b)
    assert (iv.mean, iv.lo, iv.hi) == pytest.approx((2.0, 2.0, 2.0))
    assert hierarchical_bootstrap(a).fmt() == "3.000 [3.000, 3.000]"


def test_verdicts():
    assert verdict(Interval(1.0, 0.2, 1.8), +1) == "holds"
    assert verdict(Interval(1.0, 0.2, 1.8), -1) == "does not hold"
    assert verdict(Interval(-1.0, -1.8, -0.2), -1) == "holds"
    assert verdict(Interval(0.1, -0.2, 0.4), +1) == "not settled"
    assert verdict(Interval(0.1, float("nan"), float("nan")), +1).startswith("not settled")
    with pytest.raises(ValueError):
        verdict(Interval(0, 0, 0), 0)
    assert equivalence_verdict(Interval(0.0, -0.1, 0.1), 0.2) == "holds"
    assert equivalence_verdict(Interval(0.0, -0.3, 0.1), 0.2) == "not settled"
    assert equivalence_verdict(Interval(-0.5, -0.6, -0.3), 0.2) == "does not hold"


def _row(method, seed, reward, damaged=False, speed=0.4, road="rectangle_round", direction="ccw", stop=False):
    return {"method": method, "train_seed": seed, "reward_per_s": reward, "avg_speed": 0.3,
            "avg_abs_alpha": 0.1, "near_out_of_lane": 0.0, "jerk1_steer": 0.05, "left_lane": stop,
            "damaged": damaged, "max_speed": speed, "road": road + ("-D" if damaged else ""),
            "direction": direction, "duration_s": 300.0}


def test_findings_sign_and_verdict_on_made_up_runs():
    rows = []
    for s in range(3):
        rows += [_row("GVF-BCQ", s, 2.5 + 0.1 * s), _row("GVF-BCQ", s, 2.6 + 0.1 * s, damaged=True)]
        rows += [_row("E2E-BCQ", s, 1.0 + 0.1 * s, stop=True), _row("E2E-BCQ", s, 1.1, damaged=True)]
    f = {x["finding"].split(",")[0] + x["finding"].split(",")[1][:8]: x for x in findings(rows)}
    reward = next(x for x in findings(rows) if "E2E-BCQ, reward" in x["finding"])
    assert reward["effect"].mean == pytest.approx(np.mean([2.5, 2.6, 2.6, 2.7, 2.7, 2.8]) -
                                                  np.mean([1.0, 1.1, 1.1, 1.1, 1.2, 1.1]))
    assert reward["verdict"] == "holds"
    stops = next(x for x in findings(rows) if "emergency-stop" in x["finding"])
    assert stops["effect"].mean == pytest.approx(-0.5) and stops["verdict"] == "holds"
    # no MPC rows: no MPC finding
    assert not any("MPC" in x["finding"] for x in f.values())
    assert not any("oracle" in x["finding"] for x in f.values())  # no oracle rows
    oracle = rows + [_row("LowDim-BCQ", s, 3.0) for s in range(3)] + [_row("LowDim-BCQ", s, 3.1, damaged=True) for s in range(3)]
    gap = next(x for x in findings(oracle) if "oracle (LowDim-BCQ), emergency-stop" in x["finding"])
    assert gap["effect"].mean == pytest.approx(0.0)  # GVF-BCQ stopped in none of its runs either
    gap = next(x for x in findings(oracle) if "oracle (LowDim-BCQ), reward" in x["finding"])
    assert gap["effect"].mean == pytest.approx(np.mean([2.5, 2.6, 2.6, 2.7, 2.7, 2.8]) - 3.05)
    text = seed_report(rows)
    assert "| GVF-BCQ-0.4-CCW | rectangle_round | 2.68 |" in text
    assert "| E2E-BCQ-0.4-CCW | rectangle_round | 1.26 |" in text


def test_torcs_findings_from_the_last_evaluation_of_each_seed():
    from gvfrl.evaluation.torcs_plots import final_values, findings_table

    def run(seed, length, alpha):
        steps = np.array([1000, 2000])
        sc = {}
        for road, (ln, al) in {"dirt-4": (length, alpha), "spring": (length + 10, alpha)}.items():
            sc[f"eval_episode_length_{road}"] = (steps, np.array([1.0, ln]))  # only the last counts
            sc[f"eval_mean_abs_alpha_{road}"] = (steps, np.array([0.9, al]))
        sc["eval_episode_length_mean"] = (steps, np.array([0.0, 999.0]))  # the tracks' mean: excluded
        return {"seed": seed, "scalars": sc}
    runs = {"gvf_ddpg": [run(0, 200, 0.1), run(1, 190, 0.12)], "ddpg_image": [run(0, 50, 0.3), run(1, 60, 0.3)]}
    roads = ["dirt-4", "spring", "mean"]
    assert final_values(runs["gvf_ddpg"], "episode_length", roads) == {0: [200.0, 210.0], 1: [190.0, 200.0]}
    text = findings_table(runs, roads)
    # episode length: 200 - 60 = 140 on average; every resample favours GVF-DDPG
    line = next(l for l in text.splitlines() if "| episode_length |" in l and "ddpg_image" in l)
    assert "| 140.000 [" in line and "**holds**" in line
    alpha = next(l for l in text.splitlines() if "| mean_abs_alpha |" in l)
    assert "| -0.190 [" in alpha and "**holds**" in alpha
    assert "myopic" not in text  # no ablation runs: no ablation rows


def test_seed_curves_average_the_seeds(tmp_path):
    from gvfrl.evaluation.seed_curves import plot_seed_curves, seed_scalars
    for seed, scale in ((0, 1.0), (1, 3.0)):
        for learner, names in (("gvf", ("loss_gvf", "rho_bar", "td_error_alpha@0")), ("bcq", ("loss_actor",))):
            d = tmp_path / "train" / f"seed{seed}" / learner / learner / "scalars"
            d.mkdir(parents=True)
            for n in names:
                (d / f"{n}.csv").write_text("".join(f"{s},{scale * s}\n" for s in (10, 20, 30)))
    runs = seed_scalars(tmp_path / "train", "gvf")
    assert len(runs) == 2 and list(runs[1]["rho_bar"][1]) == [30.0, 60.0, 90.0]
    written = plot_seed_curves(tmp_path, tmp_path / "fig")
    assert sorted(p.name for p in written) == ["bcq_curves.png", "gvf_curves.png"]


def test_only_positive_losses_get_a_log_axis():
    """The actor's loss is -Q (negative): a log axis would draw an empty panel."""
    from gvfrl.evaluation.seed_curves import log_scale
    assert log_scale("loss_qvalue", 1e-3) and log_scale("td_error_alpha@0", 0.2)
    assert not log_scale("loss_actor", -40.0) and not log_scale("loss_gvf", 0.0)
    assert not log_scale("rho_bar", 0.4) and not log_scale("loss_gvf", None)
