"""Waypoint files, road assignment, eq. 13-14 labels, the expert's waypoint clean-up."""


import numpy as np
import pytest

from gvfrl.bags.config import ExpertConfig, RoadSpec
from gvfrl.bags.expert import clean_waypoints, record_expert_waypoints
from gvfrl.bags.labels import (
    driving_direction,
    label_poses,
    load_roads_file,
    load_waypoints,
    match_road,
    save_roads_file,
    save_waypoints,
)
from gvfrl.sim.road import Road
from gvfrl.sim.worlds import load_world

R = 1.5


def circle(n=400):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([R * np.cos(th), R * np.sin(th)], 1)


def test_waypoint_files_round_trip(tmp_path):
    pts = circle(50)
    save_waypoints(tmp_path / "c.csv", pts)
    np.testing.assert_allclose(load_waypoints(tmp_path / "c.csv"), pts, atol=1e-6)
    (tmp_path / "c.yaml").write_text("points:\n" + "".join(f"  - [{x}, {y}]\n" for x, y in pts))
    np.testing.assert_allclose(load_waypoints(tmp_path / "c.yaml"), pts)
    (tmp_path / "bad.csv").write_text("x,y\n1,2\n3,oops\n4,5\n")
    with pytest.raises(ValueError, match=r"bad.csv, line 3"):
        load_waypoints(tmp_path / "bad.csv")
    with pytest.raises(FileNotFoundError, match="missing.csv"):
        load_waypoints(tmp_path / "missing.csv")


def test_roads_file_and_matching(tmp_path):
    save_waypoints(tmp_path / "wp" / "a.csv", circle(10))
    specs = [RoadSpec(pattern="oval_*", waypoints="wp/a.csv"), RoadSpec(pattern="*", waypoints="wp/a.csv", crossing=True)]
    save_roads_file(tmp_path / "roads.yaml", specs)
    got = load_roads_file(tmp_path / "roads.yaml")
    assert got[0].waypoints == str(tmp_path / "wp/a.csv")
    assert match_road("oval_ccw_x", got) is got[0]
    assert match_road("circle_cw", got) is got[1]
    with pytest.raises(KeyError, match="no road pattern matches bag 'z'"):
        match_road("z", got[:1])
    (tmp_path / "bad.yaml").write_text("roads:\n  - {pattern: '*', waypoint: a.csv}\n")
    with pytest.raises(ValueError, match=r"roads\[0\]: unknown keys \['waypoint'\]"):
        load_roads_file(tmp_path / "bad.yaml")


def test_labels_on_a_circle_are_analytic():
    road = Road(circle(2000), 0.38)
    th = np.linspace(0.1, 6.0, 30)
    off = 0.1 * np.sin(3 * th)  # + left of CCW travel = towards the centre
    r = R - off
    x, y = r * np.cos(th), r * np.sin(th)
    dyaw = 0.2 * np.cos(th)
    yaw = th + np.pi / 2 - dyaw  # beta = heading - yaw = dyaw
    a, b, _ = label_poses(road, x, y, yaw, np.zeros(30, int))
    np.testing.assert_allclose(a, off / 0.38, atol=2e-4)
    np.testing.assert_allclose(b, dyaw, atol=5e-3)
    # the same poses driven the other way round: sign conventions follow the driving direction
    assert driving_direction(road, x, y, yaw) == "forward"
    assert driving_direction(road, x, y, yaw + np.pi) == "reverse"
    a2, b2, _ = label_poses(road.reversed(), x, y, yaw + np.pi, np.zeros(30, int))
    np.testing.assert_allclose(a2, -off / 0.38, atol=2e-4)
    np.testing.assert_allclose(b2, dyaw, atol=5e-3)


def test_crossing_road_uses_the_sliding_window():
    world = load_world("jackal", "figure8")
    road = world.road
    assert road.crossing
    # drive along the centreline through the crossing, 3 cm left of it
    s = np.arange(0.0, road.length, 0.05)
    pts, hd = zip(*(road.point_at(v) for v in s))
    pts, hd = np.asarray(pts), np.asarray(hd)
    x = pts[:, 0] - 0.03 * np.sin(hd)
    y = pts[:, 1] + 0.03 * np.cos(hd)
    a, b, idx = label_poses(road, x, y, hd, np.zeros(len(s), int), window=10)
    np.testing.assert_allclose(a, 0.03 / road.half_width, atol=0.02)
    assert np.abs(b).max() < 0.1
    # the window never jumps branches: consecutive indices stay close (mod N)
    step = np.abs(np.diff(idx))
    step = np.minimum(step, len(road) - step)
    assert step.max() <= 10


def test_expert_waypoints_cleaned_into_one_loop():
    for name in ("circle", "figure8"):
        road = load_world("jackal", name).road
        raw = record_expert_waypoints(road, ExpertConfig(), np.random.default_rng(1))
        wp = clean_waypoints(raw, 0.025)
        seg = np.linalg.norm(np.diff(np.vstack([wp, wp[:1]]), axis=0), axis=1)
        assert seg.min() >= 0.025 - 1e-12
        # one lap: the overlap is gone, the figure-8 was not cut at its crossing
        assert abs(seg.sum() - road.length) < 0.03 * road.length, name
        q = road.query(wp, np.zeros(len(wp)))
        assert np.abs(q.offset).max() < 4 * ExpertConfig().offset_std
        assert len(raw) > len(wp)
