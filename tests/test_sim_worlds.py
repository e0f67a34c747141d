"""World definition files: the built-in sets and the refusal of bad files."""

import textwrap

import pytest

from gvfrl.sim.worlds import WorldFileError, list_roads, load_road_spec, load_world

GOOD = """\
name: {name}
world: jackal
split: train
shape: polygon
control_points: [[0, 0], [3, 0], [3, 2], [0, 2]]
lane_width: 0.76
surface: carpet_a
"""


def write(tmp_path, text, name="road"):
    p = tmp_path / f"{name}.yaml"
    p.write_text(textwrap.dedent(text))
    return p


def test_builtin_sets_as_specified():
    train, test = list_roads("jackal", "train"), list_roads("jackal", "test")
    assert len(train) == 6 and "figure8" in train and "rectangle" in train and "circle" in train
    assert sorted(test) == sorted(["rectangle_round", "oval", "complex", "rectangle_round-D",
                                   "oval-D", "complex-D"])
    tt = list_roads("torcs", "test")
    assert {"a-speedway", "alpine-2", "dirt-4", "evo-2-r", "spring", "wheel-2"} == set(tt)
    assert len(list_roads("torcs", "train")) >= 8
    for n in tt + list_roads("torcs", "train"):
        s = load_road_spec(f"envs/torcs/{n}.yaml")
        assert 10 <= s.lane_width <= 15
    for n in test:
        assert load_road_spec(f"envs/jackal/{n}.yaml").surface == "carpet_b"
        assert load_road_spec(f"envs/jackal/{n}.yaml").damaged == n.endswith("-D")
    for n in train:
        assert load_road_spec(f"envs/jackal/{n}.yaml").surface == "carpet_a"


@pytest.mark.parametrize("name", ["g-track-1", "spring", "a-speedway"])
def test_torcs_tracks_car_scale(name):
    road = load_world("torcs", name).road
    assert 1000 <= road.length <= 4000


def test_good_file_loads(tmp_path):
    spec = load_road_spec(write(tmp_path, GOOD.format(name="road")))
    assert spec.lane_width == 0.76 and spec.shape == "polygon"


@pytest.mark.parametrize("edit, field", [
    (lambda t: t + "colour: red\n", "colour"),
    (lambda t: t.replace("[[0, 0], [3, 0], [3, 2], [0, 2]]", "[[0, 0], [3, 0]]"),
     "control_points"),
    (lambda t: t.replace("lane_width: 0.76", "lane_width: 0"), "lane_width"),
    (lambda t: t.replace("lane_width: 0.76", "lane_width: -1"), "lane_width"),
    (lambda t: t.replace("surface: carpet_a", "surface: lava"), "surface"),
    (lambda t: t.replace("split: train", "split: val"), "split"),
    (lambda t: t.replace("name: road", "name: other"), "name"),
    (lambda t: t + "marking:\n  glitter: 1\n", "marking.glitter"),
    (lambda t: t.replace("[[0, 0], [3, 0], [3, 2], [0, 2]]",
                         "[[0, 0], [2, 2], [2, 0], [0, 2]]"), "crossing"),
    (lambda t: t + "crossing: true\n", "crossing"),
])
def test_bad_file_names_file_and_field(tmp_path, edit, field):
    p = write(tmp_path, edit(GOOD.format(name="road")))
    with pytest.raises(WorldFileError) as e:
        load_road_spec(p)
    assert str(p) in str(e.value) and field in str(e.value)


def test_not_yaml(tmp_path):
    p = write(tmp_path, "name: [unclosed\n")
    with pytest.raises(WorldFileError, match=str(p)):
        load_road_spec(p)


def test_adding_a_road_is_adding_a_file(tmp_path):
    (tmp_path / "jackal").mkdir()
    write(tmp_path / "jackal", GOOD.format(name="mine"), name="mine")
    assert list_roads("jackal", envs_dir=tmp_path) == ["mine"]
    w = load_world("jackal", "mine", envs_dir=tmp_path)
    assert w.road.half_width == pytest.approx(0.38)


def test_damaged_variants_repeat_their_base():
    """A -D road is its base road with damaged markings: same split, shape, geometry, lane and
    surface (a copy-paste slip in its control points would silently test a different road).
    The damaged training variants (section 10 of docs/results_readable.md) are the one
    exception to the split: they are ``train_extra`` (never collected unless named) whatever
    their base's training split."""
    damaged = [n for n in list_roads("jackal") if n.endswith("-D")]
    assert len(damaged) == 9
    for n in damaged:
        s = load_road_spec(f"envs/jackal/{n}.yaml")
        b = load_road_spec(f"envs/jackal/{s.base}.yaml")
        assert s.damaged and not b.damaged and n == f"{s.base}-D", n
        for f in ("shape", "control_points", "corner_radius", "lane_width", "surface"):
            assert getattr(s, f) == getattr(b, f), (n, f)
        if s.split == "train_extra":
            assert b.split in ("train", "train_extra"), n
        else:
            assert s.split == b.split, n
    train_d = {n for n in damaged if load_road_spec(f"envs/jackal/{n}.yaml").split == "train_extra"}
    assert train_d == {"rectangle-D", "kidney-D", "skyline1-D", "skyline2-D"}
    from gvfrl.bags.collect import plan_jobs
    from gvfrl.bags.config import CollectConfig
    assert not train_d & {j.road for j in plan_jobs(CollectConfig())}  # collected only when named


@pytest.mark.parametrize("name", ["kidney-D", "skyline1-D"])
def test_a_damaged_training_road_changes_only_its_markings(name):
    """Its floor is its base's (the pattern is seeded by the base's name), texel for texel,
    everywhere more than 1.3 m from the centreline (stray marks lie within 0.9 + 0.25 m of it);
    on the tape itself, damage removes bright texels. A damaged road that repainted its floor
    would teach the network a floor, not damage."""
    import cv2
    import numpy as np

    d, b = load_world("jackal", name), load_world("jackal", name.removesuffix("-D"))
    assert d.gray.shape == b.gray.shape and (d.x0, d.y1) == (b.x0, b.y1)
    px = np.stack([(b.road.points[:, 0] - b.x0) / b.res - 0.5, (b.y1 - b.road.points[:, 1]) / b.res - 0.5], 1)
    near = np.zeros(b.gray.shape, np.uint8)
    cv2.polylines(near, [np.round(px).astype(np.int32)], True, 1, thickness=int(2 * 1.3 / b.res))
    far = near == 0
    assert far.mean() > 0.3
    np.testing.assert_array_equal(d.texture[far], b.texture[far])
    band = [np.zeros(b.gray.shape, np.uint8) for _ in range(2)]
    for m, r in zip(band, (0.34, 0.47)):
        cv2.polylines(m, [np.round(px).astype(np.int32)], True, 1, thickness=int(2 * r / b.res))
    tapes = (band[1] == 1) & (band[0] == 0)  # 0.34-0.47 m out: the tapes (0.38-0.43 m)
    bright = lambda w: int((w.gray[tapes] > 200).sum())
    assert bright(d) < 0.95 * bright(b)


def test_validation_roads_have_what_the_test_grid_fails_on():
    """Choices are made on the validation roads (issue 26), so they carry the test roads'
    hardest features: a corner as tight as complex's, and each kind of damage of the -D roads."""
    specs = {s: [load_road_spec(f"envs/jackal/{n}.yaml") for n in list_roads("jackal", s)]
             for s in ("validation", "test")}
    tightest = {s: min(r.corner_radius for r in v if r.shape == "polygon" and not r.damaged)
                for s, v in specs.items()}
    assert tightest["validation"] <= tightest["test"] == 0.3
    for kind in ("gaps", "fade", "distractors"):
        assert any(getattr(r.marking, kind) for r in specs["test"])
        assert any(getattr(r.marking, kind) for r in specs["validation"]), kind
