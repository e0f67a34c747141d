"""Generated training roads (gvfrl.sim.road_gen): exact polygons, the clearance check against a
known answer, determinism, and the committed files being the generator's own output."""

import math

import numpy as np
import pytest

from gvfrl.bags.collect import plan_jobs
from gvfrl.bags.config import CollectConfig
from gvfrl.sim.road import circle_centerline, polygon_centerline
from gvfrl.sim.road_gen import (SkylineConfig, corner_turns, generate_skyline, main,
                                min_clearance, skyline_points, write_road_file)
from gvfrl.sim.worlds import ENVS_DIR, list_roads, load_road_spec


def _area(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_one_bottom_notch_is_the_exact_polygon():
    """A 3 x 2 rectangle in three 1 m columns, the middle one raised 0.5 m on the bottom edge:
    eight vertices, counter-clockwise, six left turns and two right ones (against the loop)."""
    p = skyline_points([0, 1, 2, 3], [0, 0.5, 0], [0, 3], [2])
    expect = [(0, 0), (1, 0), (1, 0.5), (2, 0.5), (2, 0), (3, 0), (3, 2), (0, 2)]
    np.testing.assert_allclose(p, expect)
    assert _area(p) == pytest.approx(3 * 2 - 0.5)
    t = corner_turns(p)
    np.testing.assert_allclose(t, [math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2,
                                   math.pi / 2, math.pi / 2, math.pi / 2, math.pi / 2])
    assert t.sum() == pytest.approx(2 * math.pi)


def test_columns_of_equal_height_leave_no_vertex():
    p = skyline_points([0, 1, 2, 3], [0, 0, 0], [0, 1.5, 3], [2, 2])
    np.testing.assert_allclose(p, [(0, 0), (3, 0), (3, 2), (0, 2)])


def test_clearance_on_a_circle_is_the_chord():
    """On a circle of radius R, points more than s apart along the road are at least the chord
    2 R sin(s / 2R) apart."""
    r, sp, s = 1.5, 0.01, 1.0
    line = circle_centerline(np.zeros(2), r, sp)
    sp_true = 2 * math.pi * r / len(line)
    got = min_clearance(line, sp_true, s)
    assert got == pytest.approx(2 * r * math.sin(s / (2 * r)), abs=2 * sp)


def test_clearance_sees_a_narrow_notch():
    """A notch 0.6 m wide brings two stretches of the road 0.6 m together."""
    p = skyline_points([0, 2, 2.6, 5], [0, 1.5, 0], [0, 5], [3])
    line = polygon_centerline(p, 0.0, 0.01)
    assert min_clearance(line, 0.01, 2.0) == pytest.approx(0.6, abs=0.02)


@pytest.mark.parametrize("seed", [1, 2, 7])
def test_generated_loops_turn_both_ways_and_keep_clear(seed):
    cfg = SkylineConfig()
    cp, radius = generate_skyline(seed, cfg)
    cp2, radius2 = generate_skyline(seed, cfg)
    np.testing.assert_array_equal(cp, cp2)
    assert radius == radius2 and cfg.corner_radius[0] <= radius <= cfg.corner_radius[1]
    assert _area(cp) > 0                                   # counter-clockwise
    t = corner_turns(cp)
    assert np.allclose(np.abs(t), math.pi / 2)             # rectilinear
    assert (t < 0).sum() >= 2 and t.sum() == pytest.approx(2 * math.pi)
    line = polygon_centerline(cp, radius, cfg.spacing)
    assert min_clearance(line, cfg.spacing, 2 * cfg.min_gap) >= cfg.min_gap
    assert not np.array_equal(cp, generate_skyline(seed + 100, cfg)[0])


def test_impossible_ranges_are_refused():
    with pytest.raises(RuntimeError, match="seed 3"):
        generate_skyline(3, SkylineConfig(min_column=3.0), max_tries=20)


@pytest.mark.parametrize("name,seed", [("skyline1", 1), ("skyline2", 2)])
def test_committed_roads_are_the_generators_output(tmp_path, name, seed):
    """envs/jackal/<name>.yaml is what the command in its description writes: a change to the
    generator that would move a training road fails here, not silently in the data."""
    committed = ENVS_DIR / "jackal" / f"{name}.yaml"
    spec = load_road_spec(committed)
    assert f"--seed {seed} --name {name}" in spec.description and spec.split == "train_extra"
    out = write_road_file(tmp_path / f"{name}.yaml", name, seed)
    assert out.read_text() == committed.read_text()


def test_extra_roads_are_not_a_default(tmp_path):
    """train_extra roads are collected on only when named."""
    train = list_roads("jackal", "train")
    assert "skyline1" not in train and "skyline1" in list_roads("jackal", "train_extra")
    assert {j.road for j in plan_jobs(CollectConfig())} == set(train)
    named = plan_jobs(CollectConfig(roads=["circle", "skyline1"]))
    assert {j.road for j in named} == {"circle", "skyline1"}


def test_cli_writes_a_loadable_file_and_keeps_an_existing_one(tmp_path, capsys):
    main(["--seed", "2", "--name", "mine", "--out", str(tmp_path)])
    spec = load_road_spec(tmp_path / "mine.yaml")
    assert spec.name == "mine" and spec.world == "jackal" and len(spec.control_points) >= 8
    with pytest.raises(SystemExit, match="--overwrite"):
        main(["--seed", "3", "--name", "mine", "--out", str(tmp_path)])
    main(["--seed", "3", "--name", "mine", "--out", str(tmp_path), "--overwrite"])
    assert load_road_spec(tmp_path / "mine.yaml").control_points != spec.control_points
