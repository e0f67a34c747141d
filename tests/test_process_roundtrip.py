"""Round trip simulator -> bag -> dataset: labels, speed and images against the simulator's
truth logged at every 10 Hz step during collection; ROS1 and ROS2 bags of one drive agree."""

import numpy as np
import pytest
import torch

from gvfrl.bags.build import KEYS, build_dataset
from gvfrl.bags.collect import collect
from gvfrl.bags.config import CollectConfig, ExpertConfig, LocalizationNoiseConfig, ProcessConfig
from gvfrl.data.dataset import open_dataset

ROADS = ["circle", "figure8"]  # figure8 crosses itself: the eq. 14 window search
NOISE_FREE = dict(
    localization=LocalizationNoiseConfig(bias_std=0.0, jitter_std=0.0, yaw_bias_std=0.0, yaw_jitter_std=0.0),
    expert=ExpertConfig(offset_std=0.0, noise_std=0.0),
)


def _collect(out, **kw):
    cfg = CollectConfig(out=str(out), roads=kw.pop("roads", ROADS), seconds_per_bag=kw.pop("seconds", 2.5),
                        test_carpet_fraction=0.0, progress=False, **kw)
    collect(cfg, verbose=False, truth_images=True)
    return out


def _process(bags, out):
    cfg = ProcessConfig(inputs=[str(bags)], out=str(out), roads_file=str(bags / "roads.yaml"), workers=1,
                        progress=False)
    build_dataset(cfg, verbose=False)
    return open_dataset(out)


def _aligned(td, meta, bags):
    """Per bag: (dataset rows mask, truth arrays at the rows' times)."""
    for b in meta["bags"]:
        tr = dict(np.load(bags / f"{b['bag']}.truth.npz"))
        m = td["bag_id"].numpy() == b["bag_id"]
        t_abs = b["start_ns"] + np.round(td["stamp"].numpy()[m] * 1e9).astype(np.int64)
        i = np.searchsorted(tr["t"], t_abs)
        assert np.all(tr["t"][i] == t_abs), "grid times must be the simulator's step times"
        yield b, m, {k: v[i] for k, v in tr.items()}


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    d = tmp_path_factory.mktemp("clean")
    bags = _collect(d / "bags", **NOISE_FREE)
    td, meta = _process(bags, d / "ds")
    return bags, td, meta


def test_noise_free_labels_match_the_simulator(clean):
    bags, td, meta = clean
    assert len(meta["bags"]) == 4
    for b, m, tr in _aligned(td, meta, bags):
        assert b["direction"] == ("forward" if "_ccw_" in b["bag"] else "reverse"), b["bag"]
        a, be, v = td["alpha"].numpy()[m], td["beta"].numpy()[m], td["speed"].numpy()[m]
        assert np.abs(a - tr["alpha"]).max() < 0.01, b["bag"]
        assert np.abs(be - tr["beta"]).max() < 0.03, b["bag"]
        # speed: change of position over the previous step vs the simulator's instantaneous speed
        assert np.sqrt(np.mean((v - tr["speed"]) ** 2)) < 0.03, b["bag"]
        np.testing.assert_allclose(td["action"].numpy()[m], np.stack([tr["steer"], tr["target_speed"]], 1), atol=1e-6)


def test_images_through_the_bag_match_the_direct_render(clean):
    bags, td, meta = clean
    for b, m, tr in _aligned(td, meta, bags):
        pix = td["pixels"].numpy()[m][:, 0].astype(float)
        mad = np.abs(pix - tr["policy_images"]).mean(axis=(1, 2))
        assert mad.max() <= 3.0, (b["bag"], mad.max())


def test_noisy_localization_labels_within_the_noise(tmp_path):
    loc = LocalizationNoiseConfig()
    exp = ExpertConfig()
    bags = _collect(tmp_path / "bags", roads=["circle"], seconds=3.0, localization=loc, expert=exp)
    td, meta = _process(bags, tmp_path / "ds")
    H = 0.38
    # the localization error is repeatable (a map-fixed field, also in the expert's waypoints),
    # so the label error stays within the error's own size: bias + the expert's offset
    for b, m, tr in _aligned(td, meta, bags):
        da = (td["alpha"].numpy()[m] - tr["alpha"]) * H
        db = td["beta"].numpy()[m] - tr["beta"]
        assert np.sqrt(np.mean(da ** 2)) < loc.bias_std + exp.offset_std, b["bag"]
        assert np.sqrt(np.mean(db ** 2)) < 3 * loc.yaw_bias_std + 0.04, b["bag"]
        assert np.corrcoef(td["beta"].numpy()[m], tr["beta"])[0, 1] > 0.9


def test_ros1_and_ros2_bags_of_one_drive_give_the_same_dataset(tmp_path):
    out = {}
    for fmt in ("ros1", "ros2_mcap"):
        bags = _collect(tmp_path / fmt, roads=["circle"], directions=["ccw"], seconds=1.5, format=fmt, truth=False)
        out[fmt], _ = _process(bags, tmp_path / f"ds_{fmt}")
    for k in KEYS:
        assert torch.equal(out["ros1"][k], out["ros2_mcap"][k]), k
