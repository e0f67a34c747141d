"""Tests of the MPC baseline (gvfrl.control.mpc): closed loop with the unicycle model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gvfrl.control import MPCController, ReferencePath, noisy_pose, thin_waypoints

DT = 0.1

pytestmark = pytest.mark.filterwarnings("error")


def circle(radius=1.5, n=2000, cw=False):
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    pts = np.column_stack([radius * np.cos(th), radius * np.sin(th)])
    return pts[::-1] if cw else pts


def unicycle_step(pose, action, k=2.0):
    """The model the MPC assumes: omega = k * steer, v = target speed."""
    x, y, yaw = pose
    steer, v = float(action[0]), float(action[1])
    return (x + v * math.cos(yaw) * DT, y + v * math.sin(yaw) * DT, yaw + k * steer * DT)


def test_thinning_enforces_min_spacing_then_downsamples():
    pts = np.column_stack([np.arange(0, 1.0, 0.01), np.zeros(100)])  # 1 cm spacing
    thin = thin_waypoints(pts, min_spacing=0.025, downsample=1)
    gaps = np.diff(thin[:, 0])
    assert (gaps >= 0.025 - 1e-12).all() and gaps.max() < 0.035
    np.testing.assert_allclose(thin_waypoints(pts, 0.025, 4), thin[::4])
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        thin_waypoints(np.zeros((5, 3)))


def test_reference_path_of_a_circle_has_its_length_and_tangent():
    path = ReferencePath(thin_waypoints(circle(2.0)), closed=True)
    assert path.length == pytest.approx(2 * np.pi * 2.0, rel=2e-3)
    s = path.project(np.array([0.0, 2.1]))  # top of the CCW circle: tangent points to -x
    assert path.heading(s) == pytest.approx(math.pi, abs=0.02) or path.heading(s) == pytest.approx(-math.pi, abs=0.02)
    np.testing.assert_allclose(np.hypot(*path.position(np.linspace(0, path.length, 50)).T), 2.0, atol=2e-3)


def test_straight_line_from_an_offset_start_converges():
    line = np.column_stack([np.linspace(0.0, 30.0, 1200), np.zeros(1200)])
    mpc = MPCController(line, closed=False)
    pose = (0.5, 0.3, 0.4)  # 30 cm left of the line, heading 23 deg away from it
    ys = []
    for _ in range(120):
        a = mpc(pose)
        assert -math.pi / 2 <= a[0] <= math.pi / 2 and 0.1 <= a[1] <= 0.6
        pose = unicycle_step(pose, a)
        ys.append(pose[1])
    assert max(abs(y) for y in ys[60:]) < 0.01  # within 1 cm after 6 s
    assert abs(pose[2]) < 0.01
    assert mpc.last_info["success"]


@pytest.mark.parametrize("cw", [False, True])
def test_circle_from_an_offset_start_converges(cw):
    radius = 1.5
    mpc = MPCController(circle(radius, cw=cw))
    sign = -1.0 if cw else 1.0
    pose = (radius + 0.2, 0.0, sign * (math.pi / 2) + 0.3)
    errors, yaw_rates = [], []
    for _ in range(200):
        a = mpc(pose)
        pose = unicycle_step(pose, a)
        errors.append(math.hypot(pose[0], pose[1]) - radius)
        yaw_rates.append(2.0 * a[0])
    assert max(abs(e) for e in errors[100:]) < 0.01  # within 1 cm after 10 s
    v = float(a[1])
    # closed-loop steady state turns at v / R (sign: CCW left, CW right)
    assert np.mean(yaw_rates[150:]) == pytest.approx(sign * v / radius, rel=0.05)


def test_steady_state_yaw_rate_on_a_circle_is_v_over_r():
    radius = 1.5
    mpc = MPCController(circle(radius))
    pose = (radius, 0.0, math.pi / 2)  # on the circle, tangent heading
    for _ in range(12):  # let the previous-command penalty settle on the solver's own output
        v, omega = mpc.solve(pose)
    assert v == pytest.approx(0.4, abs=0.01)
    assert omega == pytest.approx(v / radius, rel=0.10)
    mpc.reset(command=(v, v / radius))
    v, omega = mpc.solve(pose)  # consistent previous command: one solve suffices
    assert omega == pytest.approx(v / radius, rel=0.10)
    steer = mpc(pose)[0]
    assert steer == pytest.approx(omega / 2.0, rel=0.10)


def test_noisy_localization_still_tracks():
    rng = np.random.default_rng(0)
    radius = 1.5
    mpc = MPCController(circle(radius))
    pose = (radius, 0.0, math.pi / 2)
    errs = []
    for _ in range(200):
        pose = unicycle_step(pose, mpc(noisy_pose(pose, rng, std_xy=0.02, std_yaw=0.02)))
        errs.append(abs(math.hypot(pose[0], pose[1]) - radius))
    assert np.mean(errs) < 0.03  # stays well inside the 0.38 m half lane


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="speed_bounds"):
        MPCController(circle(), target_speed=0.9)
    with pytest.raises(ValueError, match="pose"):
        MPCController(circle()).solve([0.0, float("nan"), 0.0])


def test_figure_eight_crossing_keeps_progress_and_tracks():
    """On a figure-8 the windowed projection must not jump to the other branch at the crossing."""
    t = np.linspace(0.0, 2 * np.pi, 3000, endpoint=False)
    a = 2.5
    mpc = MPCController(np.column_stack([a * np.sin(t), a * np.sin(t) * np.cos(t)]))
    length = mpc.path.length
    pose = (0.0, 0.0, math.atan2(1.0, 1.0))  # at the crossing, along the path
    progress, errors = [], []
    for _ in range(int(1.2 * length / (0.4 * DT))):  # 1.2 laps: the crossing is passed 3 times
        pose = unicycle_step(pose, mpc(pose))
        progress.append(mpc._s)
        errors.append(np.min(np.hypot(*(mpc.path.xy - np.array(pose[:2])).T)))
    ds = np.diff(np.unwrap(np.array(progress) / length * 2 * np.pi)) * length / (2 * np.pi)
    assert ds.min() > 0.02 and ds.max() < 0.06  # ~0.04 m per step, never a jump
    assert max(errors) < 0.02


def test_two_point_open_path_is_a_segment():
    path = ReferencePath(np.array([[0.0, 0.0], [2.0, 0.0]]), closed=False)
    assert path.length == pytest.approx(2.0)
    np.testing.assert_allclose(path.position(0.5), [0.5, 0.0])
    assert path.heading(1.0) == pytest.approx(0.0)
    assert path.project(np.array([1.234, 0.3])) == pytest.approx(1.234, abs=0.005)
