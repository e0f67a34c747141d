"""Road geometry against analytic shapes (circle), the figure-8 window search, mirror signs."""

import math

import numpy as np
import pytest

from gvfrl.sim.road import (Road, circle_centerline, polygon_centerline, self_intersections,
                            spline_centerline, wrap_angle)
from gvfrl.sim.worlds import load_world


@pytest.fixture(scope="module")
def circle():
    return Road(circle_centerline((0.5, -0.3), 2.0, 0.01), 0.38, "c")


def test_circle_alpha_beta_exact(circle):
    """Poses at known offsets and headings on a CCW circle of radius R = 2 m."""
    rng = np.random.default_rng(0)
    th = rng.uniform(-np.pi, np.pi, 200)
    off = rng.uniform(-0.5, 0.5, 200)  # + left = towards the centre for CCW
    dyaw = rng.uniform(-1.2, 1.2, 200)
    r = 2.0 - off
    xy = np.stack([0.5 + r * np.cos(th), -0.3 + r * np.sin(th)], 1)
    yaw = th + np.pi / 2 + dyaw
    q = circle.query(xy, yaw)
    assert np.abs(q.offset - off).max() < 1e-3
    assert np.abs(q.alpha - np.clip(off / 0.38, -1, 1)).max() < 1e-3
    assert np.abs(q.beta - np.clip(-dyaw, -np.pi / 2, np.pi / 2)).max() < 1e-3
    assert np.abs(wrap_angle(q.road_heading - (th + np.pi / 2))).max() < 1e-3
    s_true = ((th % (2 * np.pi)) * 2.0)
    assert np.abs((q.s - s_true + 6) % circle.length - 6).max() < 0.02


def test_beta_clipped_and_track_pos_unclipped(circle):
    q = circle.query([[0.5 + 2.0 - 0.6, -0.3]], [np.pi / 2 + 2.0])
    assert q.alpha[0] == pytest.approx(1.0)
    assert q.track_pos[0] == pytest.approx(0.6 / 0.38, abs=1e-3)
    assert q.beta[0] == pytest.approx(-np.pi / 2)
    assert q.angle[0] == pytest.approx(-2.0, abs=1e-3)


def test_reversed_road_negates_offset_and_flips_heading(circle):
    rev = circle.reversed()
    xy = np.array([[0.5 + 1.9, -0.3]])
    q, qr = circle.query(xy, [np.pi / 2]), rev.query(xy, [-np.pi / 2])
    assert qr.offset[0] == pytest.approx(-q.offset[0], abs=1e-6)
    assert qr.beta[0] == pytest.approx(q.beta[0], abs=1e-3)


def test_mirror_negates_alpha_beta():
    road = load_world("jackal", "kidney").road
    mir = road.mirrored()
    rng = np.random.default_rng(1)
    idx = rng.integers(0, len(road), 50)
    p = road.points[idx] + rng.normal(0, 0.15, (50, 2))
    yaw = road.heading[idx] + rng.normal(0, 0.3, 50)
    q = road.query(p, yaw)
    qm = mir.query(p * [1, -1], -yaw)
    np.testing.assert_allclose(qm.alpha, -q.alpha, atol=1e-9)
    np.testing.assert_allclose(qm.beta, -q.beta, atol=1e-9)


def test_polygon_rounded_corner_is_a_fillet():
    pts = polygon_centerline([[0, 0], [4, 0], [4, 3], [0, 3]], 0.5, 0.005)
    road = Road(pts, 0.38)
    # straight sides have zero curvature, the fillets 1 / 0.5
    k = np.abs(road.curvature())
    assert np.median(k) < 1e-6
    assert np.quantile(k, 0.99) == pytest.approx(2.0, rel=0.1)
    # perimeter: rectangle minus 4 corner cuts plus a full circle of radius 0.5
    expected = 2 * (4 + 3) - 8 * 0.5 + 2 * np.pi * 0.5
    assert road.length == pytest.approx(expected, rel=1e-3)


def test_self_intersections_counts_figure8_crossing():
    assert self_intersections(circle_centerline((0, 0), 1.0, 0.05)) == 0
    f8 = spline_centerline([[0, 0], [1.3, 1.3], [2.6, 0], [1.3, -1.3], [0, 0], [-1.3, 1.3],
                            [-2.6, 0], [-1.3, -1.3]], 0.02)
    assert self_intersections(f8, 5) == 1


def test_figure8_window_search_is_continuous_through_the_crossing():
    """Drive the figure-8's centerline with a lateral offset: the window search keeps alpha
    continuous through the crossing, the global search jumps to the other branch."""
    road = load_world("jackal", "figure8").road
    off = 0.2
    normal = np.stack([-np.sin(road.heading), np.cos(road.heading)], 1)
    p = road.points + off * normal
    prev, win_alpha = 0, []
    for k in range(len(p)):
        q = road.query(p[k:k + 1], road.heading[k:k + 1], prev_index=prev, window=10)
        prev = int(q.index[0])
        win_alpha.append(q.alpha[0])
    win_alpha = np.array(win_alpha)
    glob_alpha = road.query(p, road.heading).alpha
    assert np.abs(np.diff(win_alpha)).max() < 0.02
    assert np.abs(win_alpha - off / 0.38).max() < 0.02
    assert np.abs(np.diff(glob_alpha)).max() > 0.3  # the global search jumps at the crossing
