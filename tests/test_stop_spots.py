"""bench/stop_spots.py: where the stopped runs left the lane, placed on the road in file order,
grouped into spots, and what the road and its markings are there (known roads, known answers)."""

from __future__ import annotations

import csv
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from gvfrl.sim.worlds import load_world

_spec = importlib.util.spec_from_file_location("stop_spots", Path(__file__).parents[1] / "bench" / "stop_spots.py")
ss = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ss)


def test_spots_close_over_the_loop():
    groups = ss.cluster([0.1, 15.3, 5.0, 5.2, 9.0], length=15.4, radius=0.5)
    assert sorted(sorted(g) for g in groups) == [[0, 1], [2, 3], [4]]


def test_window_before_runs_in_driving_order_and_ends_at_the_place():
    road = load_world("jackal", "hexagon").road
    k = 300
    ccw = ss.window_before(road, k * road.spacing, "ccw", 0.5)
    cw = ss.window_before(road, k * road.spacing, "cw", 0.5)
    assert ccw[-1] == k and cw[-1] == k
    assert ccw[0] == k - 50 and cw[0] == k + 50  # 0.5 m of 0.01 m waypoints before it
    assert np.all(np.diff(ccw) == 1) and np.all(np.diff(cw) == -1)
    n = len(road.points)  # across the loop's start
    wrap = ss.window_before(road, 5 * road.spacing, "ccw", 0.5)
    assert wrap[0] == n - 45 and wrap[-1] == 5 and np.all(np.diff(wrap) % n == 1)


def test_corners_of_known_roads_and_their_turn_each_way():
    hexagon = load_world("jackal", "hexagon").road
    cs = ss.corners(hexagon)
    assert len(cs) == 6 and all(abs(c["radius_m"] - 0.45) < 0.03 for c in cs)
    for c in cs:  # a convex loop in file order (counter-clockwise) turns left at every corner
        assert ss.corner_before(hexagon, c["s_m"], "ccw", 0.3)["turn"] == "left"
        assert ss.corner_before(hexagon, c["s_m"], "cw", 0.3)["turn"] == "right"
    assert ss.corner_before(hexagon, cs[0]["s_m"] + 1.0, "ccw", 0.2)["turn"] == "straight"
    stairs = ss.corners(load_world("jackal", "stairs").road)
    assert len(stairs) == 8 and all(abs(c["radius_m"] - 0.3) < 0.03 for c in stairs)
    # stairs turns against the loop at two of its corners: right when driven counter-clockwise
    turns = [ss.corner_before(load_world("jackal", "stairs").road, c["s_m"], "ccw", 0.05)["turn"] for c in stairs]
    assert turns.count("right") == 2 and turns.count("left") == 6


def test_damage_is_zero_on_the_intact_road_and_found_on_the_damaged_one():
    intact, damaged = load_world("jackal", "stairs"), load_world("jackal", "stairs-D")
    none = ss.Damage(intact, intact, window=1.0)
    dmg = ss.Damage(damaged, intact, window=1.0)
    places = np.arange(0.0, intact.road.length, 0.5)
    assert all(none.before(s, d) == {"tape_lost_cm2": 0.0, "stray_cm2": 0.0} for s in places for d in ("ccw", "cw"))
    lost = [dmg.before(s, "ccw")["tape_lost_cm2"] for s in places]
    stray = [dmg.before(s, "ccw")["stray_cm2"] for s in places]
    assert min(lost) > 0 and max(stray) > 0  # gaps 0.15 and fade 0.2 everywhere; 12 stray marks here and there
    # windows that tile the loop count every changed texel once: a band reaching past the window
    # (a round-capped stroke, or the lane's neighbouring stretch) would count texels twice
    whole = ss.Damage(damaged, intact, window=2 * intact.road.length).before(0.0, "ccw")
    m = 15
    tile = ss.Damage(damaged, intact, window=intact.road.length / m)
    tiles = [tile.before((i + 1) * intact.road.length / m, "ccw") for i in range(m)]
    assert sum(t["tape_lost_cm2"] for t in tiles) == pytest.approx(whole["tape_lost_cm2"], rel=0.03)
    assert sum(t["stray_cm2"] for t in tiles) == pytest.approx(whole["stray_cm2"], rel=0.03)
    worst = places[int(np.argmax(lost))]
    # every other position has less (the position itself is among the road's positions)
    assert dmg.rank(worst, "ccw", step=0.5)["tape_lost_rank"] == round(1 - 1 / len(places), 2)


def _write_run(folder: Path, name: str, road: str, base: str, direction: str, poses: np.ndarray, alpha: np.ndarray):
    (folder / "runs").mkdir(parents=True, exist_ok=True)
    t = 0.1 * np.arange(1, len(poses) + 1)
    with open(folder / "runs" / f"{name}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "x", "y", "yaw", "alpha"])
        w.writerows(zip(t, poses[:, 0], poses[:, 1], poses[:, 2], alpha))
    return {"run": name, "road": road, "base_road": base, "direction": direction, "max_speed": 0.4,
            "left_lane": True, "stop_time_s": float(t[-1])}


def test_stops_of_both_directions_meet_at_the_same_place(tmp_path):
    """A counter-clockwise and a clockwise run leaving the centre at the same point of the road
    share a spot, at that point's file-order arc length: a clockwise arc length not mirrored
    back, or the stop taken for the departure, puts them apart."""
    road = load_world("jackal", "hexagon").road
    s_dep = 3.0
    rows = []
    for direction, sign in (("ccw", 1.0), ("cw", -1.0)):
        s = s_dep + sign * np.arange(-20, 11) * 0.04  # 0.8 m to the place, then 0.4 m past it
        pts = np.array([road.point_at(v)[0] for v in s])
        yaw = np.array([road.point_at(v)[1] for v in s]) + (0 if sign > 0 else math.pi)
        alpha = np.where(np.arange(len(s)) <= 20, 0.1, 0.6)  # in the centre up to the place
        rows.append(_write_run(tmp_path, f"GVF-BCQ-0.4-{direction.upper()}__hexagon-D", "hexagon-D", "hexagon",
                               direction, np.column_stack([pts, yaw]), alpha))
    with open(tmp_path / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    stops = ss.read_stops([str(tmp_path)])
    assert len(stops) == 2
    assert [ss.departure(st["trace"]) for st in stops] == [20, 20]
    arcs = [ss.place(st, road) for st in stops]
    assert arcs == pytest.approx([s_dep, s_dep], abs=0.02)
    assert len(ss.cluster(arcs, road.length, 0.5)) == 1


def test_missing_summary_names_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="summary.csv"):
        ss.read_stops([str(tmp_path)])


def test_tape_in_view_is_whole_on_the_intact_road_and_less_on_the_damaged_one():
    """At poses on the centreline the intact road shows all of its own lane tape and no stray
    tape; the damaged road, where its metre before is the most damaged, shows less of it."""
    intact, damaged = load_world("jackal", "stairs"), load_world("jackal", "stairs-D")
    env_i, env_d = ss._clean_env("stairs", "results_skyline"), ss._clean_env("stairs-D", "results_skyline")
    dmg = ss.Damage(damaged, intact, window=1.0)
    worst = max(np.arange(0.0, intact.road.length, 0.25), key=lambda s: dmg.before(s, "ccw")["tape_lost_cm2"])
    p, heading = intact.road.point_at(worst - 0.5)
    pose = (p[0], p[1], heading)
    same = ss.tape_in_view(env_i, env_i, pose)
    assert same["lane_px"] > 100 and same["visible"] == 1.0 and same["stray_px"] == 0
    assert ss.tape_in_view(env_d, env_i, pose)["visible"] < 0.9


def test_the_room_brightness_counts_what_the_room_adds():
    """Where a lamp's pool of light lies beside lshape's lane (a stop spot of the validation
    runs), the room makes hundreds of pixels as bright as tape; the road without its room makes
    none, and its lane is all visible."""
    env_i, env_b = ss._clean_env("lshape", "results_skyline"), ss._clean_env("lshape", "results_skyline", room=False)
    pose = (-1.18, -1.51, 0.98)
    lit = ss.tape_in_view(env_i, env_i, pose, env_bare=env_b)
    bare = ss.tape_in_view(env_b, env_b, pose, env_bare=env_b)
    assert lit["room_bright_px"] > 300 and lit["lane_px"] == bare["lane_px"] > 50
    assert bare["room_bright_px"] == 0 and bare["visible"] == 1.0 and bare["stray_px"] == 0
