"""The extra label beta_ahead (the road angle ``beta_ahead_m`` ahead): its geometry against a
circle's exact answer, the processor's column against the simulator's truth, and the relabel
of an existing dataset (exactly the processor's column, refusing a dataset its bags do not
give back, a missing bag, an interrupted write)."""

import json
import shutil

import numpy as np
import pytest

from gvfrl.bags.build import build_dataset
from gvfrl.bags.collect import collect
from gvfrl.bags.config import CollectConfig, ExpertConfig, LocalizationNoiseConfig, ProcessConfig
from gvfrl.bags.labels import beta_ahead, load_waypoints, project_poses
from gvfrl.bags.relabel import relabel_dataset
from gvfrl.data.dataset import DatasetError, open_dataset
from gvfrl.sim.road import Road, circle_centerline

R = 1.5  # m


def _circle() -> Road:
    return Road(circle_centerline((0.0, 0.0), R, spacing=0.01), half_width=0.38)


def test_heading_at_is_the_projections_heading():
    road = Road(circle_centerline((0.0, 0.0), R, spacing=0.2), half_width=0.38)  # coarse: interpolation shows
    rng = np.random.default_rng(0)
    xy = rng.uniform(-2, 2, (200, 2))
    q = road.query(xy, np.zeros(200))
    np.testing.assert_allclose(np.cos(road.heading_at(q.s) - q.road_heading), 1.0, atol=1e-12)


@pytest.mark.parametrize("ahead", [0.0, 0.3, 0.5, 1.0])
def test_beta_ahead_on_a_circle_is_the_arc_angle(ahead):
    """On a CCW circle, a robot on the centreline facing along it: the road 0.5 m ahead has
    turned left by d / R; driven CW (the reversed road, the robot turned round) by -d / R."""
    road = _circle()
    theta = np.linspace(0, 2 * np.pi, 37)[:-1]
    x, y = R * np.cos(theta), R * np.sin(theta)
    a, b, _, s = project_poses(road, x, y, theta + np.pi / 2, np.zeros(len(x), int))
    np.testing.assert_allclose(b, 0.0, atol=2e-3)
    np.testing.assert_allclose(beta_ahead(road, s, theta + np.pi / 2, ahead), ahead / R, atol=2e-3)
    rev = road.reversed()
    _, _, _, s = project_poses(rev, x, y, theta - np.pi / 2, np.zeros(len(x), int))
    np.testing.assert_allclose(beta_ahead(rev, s, theta - np.pi / 2, ahead), -ahead / R, atol=2e-3)


def test_beta_ahead_clips_and_rejects_bad_distances():
    road = _circle()
    _, _, _, s = project_poses(road, [R], [0.0], [np.pi / 2], [0])
    assert beta_ahead(road, s, [np.pi / 2], 3.0 * R)[0] == pytest.approx(np.pi / 2)  # 3 rad ahead: at the clip
    with pytest.raises(ValueError, match="ahead_m"):
        beta_ahead(road, s, [0.0], -0.1)


NOISE_FREE = dict(
    localization=LocalizationNoiseConfig(bias_std=0.0, jitter_std=0.0, yaw_bias_std=0.0, yaw_jitter_std=0.0),
    expert=ExpertConfig(offset_std=0.0, noise_std=0.0),
)


def _process(bags, out, **kw):
    cfg = ProcessConfig(inputs=[str(bags)], out=str(out), roads_file=str(bags / "roads.yaml"), workers=1,
                        progress=False, **kw)
    build_dataset(cfg, verbose=False)
    return open_dataset(out)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("ahead")
    collect(CollectConfig(out=str(d / "bags"), roads=["circle"], seconds_per_bag=2.5, test_carpet_fraction=0.0,
                          progress=False, **NOISE_FREE), verbose=False)
    return d / "bags"


@pytest.fixture(scope="module")
def direct(bags):
    """The bags processed with beta_ahead_m = 0.5 m."""
    out = bags.parent / "direct"
    _process(bags, out, beta_ahead_m=0.5)
    return out


@pytest.fixture(scope="module")
def plain(bags):
    """The bags processed without extra labels (copied by the tests that change it)."""
    out = bags.parent / "plain"
    _process(bags, out)
    return out


def _copy(ds, tmp_path):
    shutil.copytree(ds, tmp_path / "ds")
    return tmp_path / "ds"


def test_processed_beta_ahead_matches_the_simulators_pose(bags, direct):
    td, meta = open_dataset(direct)
    assert "beta_ahead" in meta["keys"] and meta["config"]["beta_ahead_m"] == 0.5
    spec = meta["roads"][0]
    road = Road(load_waypoints(direct / spec["waypoints"]), spec["half_width"])
    for b in meta["bags"]:
        tr = dict(np.load(bags / f"{b['bag']}.truth.npz"))
        m = td["bag_id"].numpy() == b["bag_id"]
        i = np.searchsorted(tr["t"], b["start_ns"] + np.round(td["stamp"].numpy()[m] * 1e9).astype(np.int64))
        r = road if b["direction"] == "forward" else road.reversed()
        q = r.query(np.stack([tr["x"][i], tr["y"][i]], 1), tr["yaw"][i])
        want = beta_ahead(r, q.s, tr["yaw"][i], 0.5)
        got = td["beta_ahead"].numpy()[m]
        assert np.abs(got - want).max() < 0.03, b["bag"]
        # the road ahead on a CCW circle has turned left: beta_ahead exceeds beta by about d / R
        diff = float(np.mean(got - td["beta"].numpy()[m]))
        radius = road.length / (2 * np.pi)
        assert diff == pytest.approx((0.5 if b["direction"] == "forward" else -0.5) / radius, abs=0.05), b["bag"]


def test_relabel_gives_the_processors_column_exactly(direct, plain, tmp_path):
    ds = _copy(plain, tmp_path)
    td0, meta0 = open_dataset(ds)
    assert "beta_ahead" not in td0.keys()
    before = {k: td0[k].numpy().copy() for k in ("alpha", "beta", "stamp", "pixels")}
    meta = relabel_dataset(ProcessConfig(out=str(ds), relabel=True, beta_ahead_m=0.5, progress=False), verbose=False)
    td, meta2 = open_dataset(ds)
    np.testing.assert_array_equal(td["beta_ahead"].numpy(), open_dataset(direct)[0]["beta_ahead"].numpy())
    for k, v in before.items():
        np.testing.assert_array_equal(td[k].numpy(), v)
    assert meta2 == meta and meta2["config"]["beta_ahead_m"] == 0.5 and meta2["keys"][-1] == "beta_ahead"
    assert meta2["bags"] == meta0["bags"]


def test_relabel_refuses_what_its_bags_do_not_give_back(plain, tmp_path):
    ds = _copy(plain, tmp_path)
    cfg = ProcessConfig(out=str(ds), relabel=True, beta_ahead_m=0.5, progress=False)
    with pytest.raises(ValueError, match="beta_ahead_m"):
        relabel_dataset(ProcessConfig(out=str(ds), relabel=True, progress=False))
    alpha = np.memmap(ds / "data" / "alpha.memmap", dtype=np.float32, mode="r+")
    alpha[3] += 0.25  # a dataset that is not what its bags give
    alpha.flush()
    del alpha
    with pytest.raises(ValueError, match=r"another 'alpha' at its row 3"):
        relabel_dataset(cfg, verbose=False)
    td, _ = open_dataset(ds)
    assert "beta_ahead" not in td.keys()  # nothing written


def test_relabel_finds_moved_bags_through_inputs(bags, plain, tmp_path):
    ds = _copy(plain, tmp_path)
    meta = json.loads((ds / "meta.json").read_text())
    for b in meta["bags"]:  # as if the bags had been moved since
        b["path"] = str(tmp_path / "gone" / f"{b['bag']}.bag")
    meta["config"]["inputs"] = [str(tmp_path / "gone")]
    (ds / "meta.json").write_text(json.dumps(meta))
    cfg = ProcessConfig(out=str(ds), relabel=True, beta_ahead_m=0.5, progress=False, inputs=[str(tmp_path / "gone")])
    with pytest.raises(FileNotFoundError, match="inputs=\\[<folder holding the bags>\\]"):
        relabel_dataset(cfg, verbose=False)
    cfg.inputs = [str(bags)]
    relabel_dataset(cfg, verbose=False)
    assert "beta_ahead" in open_dataset(ds)[0].keys()


def test_an_interrupted_relabel_is_refused_with_the_command(direct, tmp_path):
    ds = _copy(direct, tmp_path)
    meta = json.loads((ds / "meta.json").read_text())
    meta["keys"].remove("beta_ahead")  # the state between the data's and the dataset's meta.json
    (ds / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="relabel=true"):
        open_dataset(ds)


def test_relabel_at_another_distance_replaces_the_column_and_its_distance(direct, bags, tmp_path, monkeypatch):
    """A second relabel (0.3 m on a 0.5 m dataset) gives the processor's 0.3 m column and
    records 0.3; a relabel back to 0.5 m stopped after its first meta write (the new column may
    already be in place) leaves a dataset that is refused, never one listing the wrong distance."""
    ds = _copy(direct, tmp_path)
    relabel_dataset(ProcessConfig(out=str(ds), relabel=True, beta_ahead_m=0.3, progress=False), verbose=False)
    td, meta = open_dataset(ds)
    assert meta["config"]["beta_ahead_m"] == 0.3 and meta["keys"].count("beta_ahead") == 1
    ref, _ = _process(bags, tmp_path / "ref03", beta_ahead_m=0.3)
    np.testing.assert_array_equal(td["beta_ahead"].numpy(), ref["beta_ahead"].numpy())
    import gvfrl.bags.relabel as rl
    real, calls = rl._write_json, []

    def first_only(path, content):
        calls.append(path)
        if len(calls) > 1:
            raise KeyboardInterrupt  # the process stops here
        real(path, content)
    monkeypatch.setattr(rl, "_write_json", first_only)
    with pytest.raises(KeyboardInterrupt):
        relabel_dataset(ProcessConfig(out=str(ds), relabel=True, beta_ahead_m=0.5, progress=False), verbose=False)
    with pytest.raises(DatasetError, match="relabel=true"):
        open_dataset(ds)
