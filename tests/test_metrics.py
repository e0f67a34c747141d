"""The paper's run metrics against hand-computed values (appendix, Test Results)."""

import math

import numpy as np
import pytest

from gvfrl.evaluation.metrics import NEAR_OUT_OF_LANE, run_metrics


def test_reward_per_second_is_sum_over_duration():
    # 4 steps at 10 Hz = 0.4 s; sum of rewards 10 -> 25 per second
    m = run_metrics([1, 2, 3, 4], [0.1] * 4, [0] * 4, [0] * 4, np.zeros((4, 2)), hz=10.0)
    assert m.reward_per_s == pytest.approx(25.0)
    assert m.duration_s == pytest.approx(0.4)
    assert m.steps == 4
    # at 5 Hz the same 4 steps last 0.8 s
    m5 = run_metrics([1, 2, 3, 4], [0.1] * 4, [0] * 4, [0] * 4, np.zeros((4, 2)), hz=5.0)
    assert m5.reward_per_s == pytest.approx(12.5)


def test_jerk_definitions():
    # steer 0, 1, 3, 2: first differences 1, 2, -1 -> mean |.| = 4/3;
    # second differences 1, -3 -> mean |.| = 2
    # speed 0.2, 0.3, 0.3, 0.1: differences 0.1, 0, -0.2 -> 0.1; second -0.1, -0.2 -> 0.15
    actions = np.array([[0, 0.2], [1, 0.3], [3, 0.3], [2, 0.1]])
    m = run_metrics(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), actions)
    assert m.jerk1_steer == pytest.approx(4 / 3)
    assert m.jerk2_steer == pytest.approx(2.0)
    assert m.jerk1_speed == pytest.approx(0.1)
    assert m.jerk2_speed == pytest.approx(0.15)


def test_jerks_of_short_runs_are_zero_and_empty_run_refused():
    m = run_metrics([1.0], [0.2], [0.1], [0.1], [[0.5, 0.3]])
    assert (m.jerk1_steer, m.jerk2_steer, m.jerk1_speed, m.jerk2_speed) == (0, 0, 0, 0)
    m2 = run_metrics([1.0, 1.0], [0.2] * 2, [0.1] * 2, [0.1] * 2, [[0.5, 0.3], [0.0, 0.1]])
    assert m2.jerk1_steer == pytest.approx(0.5) and m2.jerk2_steer == 0.0
    with pytest.raises(ValueError, match="empty run"):
        run_metrics([], [], [], [], np.zeros((0, 2)))


def test_near_out_of_lane_threshold_is_strict():
    assert NEAR_OUT_OF_LANE == 0.75
    alphas = [0.75, 0.7501, -0.8, 0.1, -0.75]  # only 0.7501 and -0.8 exceed 0.75
    m = run_metrics(np.zeros(5), np.zeros(5), alphas, np.zeros(5), np.zeros((5, 2)))
    assert m.near_out_of_lane == pytest.approx(2 / 5)
    assert m.avg_abs_alpha == pytest.approx((0.75 + 0.7501 + 0.8 + 0.1 + 0.75) / 5)


def test_averages_and_flags():
    speeds = [0.1, 0.3, 0.2]
    betas = [-0.2, 0.1, 0.0]
    m = run_metrics([0.0] * 3, speeds, [0.0] * 3, betas, np.zeros((3, 2)), left_lane=True)
    assert m.avg_speed == pytest.approx(0.2)
    assert m.avg_abs_beta == pytest.approx(0.1)
    assert m.left_lane is True
    d = m.as_dict()
    assert d["steps"] == 3 and math.isclose(d["avg_speed"], 0.2)


def test_reward_formula_matches_paper_table_iv_order_of_magnitude():
    # GVF-BCQ-0.4-CCW: speed 0.32 m/s, |alpha| 0.13, |beta| 0.13 -> v (cos b - |a|) at 10 Hz
    T = 3000
    v, a, b = 0.3205, 0.1345, 0.1315
    r = np.full(T, v * (math.cos(b) - a))
    m = run_metrics(r, np.full(T, v), np.full(T, a), np.full(T, b), np.zeros((T, 2)))
    assert m.duration_s == pytest.approx(300.0)
    assert m.reward_per_s == pytest.approx(10 * v * (math.cos(b) - a))
    assert 2.5 < m.reward_per_s < 3.0  # the paper prints 2.6835


# ---------------------------------------------------- tests for surviving mutants (docs/mutation.md)
def test_left_lane_defaults_to_false_and_empty_run_message():
    m = run_metrics([1.0, 2.0], [0.2] * 2, [0.1] * 2, [0.1] * 2, np.zeros((2, 2)))
    assert m.left_lane is False
    with pytest.raises(ValueError, match=r"^run_metrics: empty run \(0 steps\)$"):
        run_metrics([], [], [], [], np.zeros((0, 2)))


def test_float32_inputs_are_accumulated_in_float64():
    """Every average and jerk is computed in float64 from the given values (a float32 trace
    of a 300 s run is summed without float32 rounding): equal to the float64 computation."""
    rng = np.random.default_rng(0)
    T = 3000
    r, v, al, be = (rng.normal(size=T).astype(np.float32) for _ in range(4))
    act = rng.normal(size=(T, 2)).astype(np.float32)
    m = run_metrics(r, v, al, be, act, hz=10.0)
    r64, al64, be64, a64 = (x.astype(np.float64) for x in (r, al, be, act))
    assert m.reward_per_s == r64.sum() / (T / 10.0)
    assert m.avg_speed == v.astype(np.float64).mean()
    assert m.avg_abs_alpha == np.abs(al64).mean()
    assert m.avg_abs_beta == np.abs(be64).mean()
    d1 = np.diff(a64, axis=0)
    assert m.jerk1_steer == np.abs(d1[:, 0]).mean() and m.jerk1_speed == np.abs(d1[:, 1]).mean()
    d2 = np.diff(d1, axis=0)
    assert m.jerk2_steer == np.abs(d2[:, 0]).mean() and m.jerk2_speed == np.abs(d2[:, 1]).mean()
    # and the float32 computation would differ: the test can tell
    assert np.float32(r.sum()) / np.float32(T / 10.0) != m.reward_per_s
