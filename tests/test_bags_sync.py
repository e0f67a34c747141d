"""Synchronization on the 10 Hz grid: hand-made streams with exact answers."""

import math

import numpy as np
import pytest

from gvfrl.bags.config import GridConfig
from gvfrl.bags.sync import (
    NoOverlap,
    hold_actions,
    interpolate_poses,
    make_grid,
    nearest_frames,
    runs,
    speed_from_poses,
    synchronize,
)


def test_make_grid_anchored():
    g = make_grid(anchor=0.05, start=0.0, end=0.42, rate_hz=10.0)
    np.testing.assert_allclose(g, [0.05, 0.15, 0.25, 0.35])


def test_linear_interpolation_exact():
    t = np.array([0.0, 0.3, 0.45, 1.0])
    x = 2.0 * t + 1.0
    y = -t
    yaw = 0.5 * t
    grid = np.arange(0.0, 1.0001, 0.1)
    gx, gy, gyaw, valid, gaps = interpolate_poses(t, x, y, yaw, grid, max_gap=1.0)
    np.testing.assert_allclose(gx, 2 * grid + 1, atol=1e-12)
    np.testing.assert_allclose(gy, -grid, atol=1e-12)
    np.testing.assert_allclose(gyaw, 0.5 * grid, atol=1e-12)
    assert valid.all() and gaps == 0


def test_yaw_interpolated_on_the_circle():
    # from +3.0 rad to -3.0 rad the short way passes through pi (0.283 rad), not through 0
    t = np.array([0.0, 1.0])
    yaw = np.array([3.0, -3.0])
    grid = np.array([0.0, 0.5, 1.0])
    _, _, gyaw, _, _ = interpolate_poses(t, np.zeros(2), np.zeros(2), yaw, grid, 2.0)
    short = 2 * math.pi - 6.0
    want = [3.0, 3.0 + short / 2, -3.0]
    d = (gyaw - np.array(want) + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    assert abs(abs(gyaw[1]) - math.pi) < 1e-12


def test_gap_longer_than_limit_splits_instead_of_bridging():
    t = np.array([0.0, 0.2, 0.4, 2.0, 2.2])  # 1.6 s gap between 0.4 and 2.0
    x = t.copy()
    grid = np.round(np.arange(0.0, 2.2001, 0.1), 10)
    _, _, _, valid, gaps = interpolate_poses(t, x, np.zeros(5), np.zeros(5), grid, max_gap=1.0)
    want = (grid <= 0.4 + 1e-9) | (grid >= 2.0 - 1e-9)
    np.testing.assert_array_equal(valid, want)
    assert gaps == 1
    # a gap within the limit is bridged
    _, _, _, valid2, gaps2 = interpolate_poses(t, x, np.zeros(5), np.zeros(5), grid, max_gap=2.0)
    assert valid2.all() and gaps2 == 0


def test_speed_is_change_of_position_over_one_step():
    x = np.array([0.0, 0.03, 0.07, 0.12, 9.0, 9.0, 9.04])
    y = np.zeros_like(x)
    valid = np.array([True, True, True, True, False, True, True])
    v = speed_from_poses(x, y, valid, 10.0)
    np.testing.assert_allclose(v[:4], [0.3, 0.3, 0.4, 0.5])  # first: forward difference
    assert np.isnan(v[4])
    np.testing.assert_allclose(v[5:], [0.4, 0.4])


def test_nearest_frame_within_tolerance():
    cam = np.array([0.0, 0.1, 0.21, 0.5])
    grid = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_array_equal(nearest_frames(cam, grid, 0.02), [0, 1, 2, -1, -1, 3])


def test_zero_order_hold_of_actions():
    t = np.array([0.0, 0.15, 0.3])
    a = np.array([[1.0, 0.1], [2.0, 0.2], [3.0, 0.3]])
    grid = np.array([-0.1, 0.0, 0.1, 0.15, 0.29, 0.3, 2.0])
    held, valid = hold_actions(t, a, grid, max_age=1.0)
    np.testing.assert_array_equal(valid, [False, True, True, True, True, True, False])
    np.testing.assert_allclose(held[1:6, 0], [1.0, 1.0, 2.0, 2.0, 3.0])


def test_runs():
    assert runs([True, True, False, True, False, False, True]) == [(0, 2), (3, 4), (6, 7)]
    assert runs([False]) == []


def _streams(n=21, drop=()):
    cam = np.array([k * 0.1 for k in range(n) if k not in drop])
    tp = np.arange(0.0, (n - 1) * 0.1 + 1e-9, 0.13)
    tp = np.append(tp, (n - 1) * 0.1)
    pose = np.stack([tp, 0.3 * tp, np.zeros_like(tp), np.zeros_like(tp)], 1)
    ta = np.arange(n) * 0.1
    act = np.stack([ta, np.arange(n, dtype=float), np.full(n, 0.3)], 1)
    return cam, pose, act


def test_synchronize_segments_done_and_last_action():
    cam, pose, act = _streams(21, drop=(7,))
    s = synchronize(cam, pose, act, GridConfig(min_segment_steps=2))
    # frame 7 dropped: segments [0..6] and [8..20]
    np.testing.assert_allclose(s.stamp, [k * 0.1 for k in range(21) if k != 7], atol=1e-9)
    assert s.segments == 2 and s.dropped_frames == 1
    assert s.done.sum() == 2 and s.done[6] and s.done[-1]
    np.testing.assert_allclose(s.action[:, 0], [k for k in range(21) if k != 7])
    # last action: previous step's action inside a segment, the row's own at a segment start
    np.testing.assert_allclose(s.last_action[:7, 0], [0, 0, 1, 2, 3, 4, 5])
    np.testing.assert_allclose(s.last_action[7:9, 0], [8, 8])
    np.testing.assert_allclose(s.speed, 0.3, atol=1e-9)
    np.testing.assert_allclose(s.x, 0.3 * s.stamp, atol=1e-12)


def test_short_segments_are_discarded():
    cam, pose, act = _streams(12, drop=(1, 3))
    s = synchronize(cam, pose, act, GridConfig(min_segment_steps=2))
    # rows 0 and 2 are segments of one step: dropped; rows 4..11 remain
    np.testing.assert_allclose(s.stamp, np.arange(4, 12) * 0.1, atol=1e-9)
    assert s.short_segments == 2 and s.segments == 1


def test_no_overlap_raises():
    cam = np.arange(0.0, 1.0, 0.1)
    pose = np.array([[5.0, 0, 0, 0], [6.0, 0, 0, 0]])
    act = np.array([[0.0, 0.0, 0.0]])
    with pytest.raises(NoOverlap, match="do not overlap"):
        synchronize(cam, pose, act, GridConfig())
