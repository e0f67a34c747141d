"""Issue 27: the noisy TORCS-like driver, its rollouts for the readability instrument, fractional
update-to-data ratios, GVF-DDPG's predictor.pt and +experiment=torcs_long."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from gvfrl.agents.ddpg import OnlineDDPGTrainer
from gvfrl.agents.ddpg_config import DDPGAlgoConfig, check_algo_config
from gvfrl.config import TorcsEnvConfig
from gvfrl.envs import TorcsLikeEnv
from gvfrl.evaluation.torcs_rollouts import DriverConfig, drive, record_rollouts
from gvfrl.sim.controllers import CarPurePursuit, CarRandomWalk

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _quiet_env(road="forza", **kw):
    return TorcsLikeEnv(roads=[road], actuation_noise=False, **kw)


# ------------------------------------------------------------------------------------ driver
def test_driver_without_noise_is_pure_pursuit():
    env = _quiet_env()
    env.reset(seed=0)
    pts = env.sim.road.points
    rw = CarRandomWalk(pts, env.sim.road.half_width, np.random.default_rng(0), offset_std=0.0,
                       steer_noise=0.0, speed_cmd_range=(0.2, 0.2))
    pp = CarPurePursuit(pts, speed_cmd=0.2)
    for x, y, yaw in [(pts[10, 0] + 1.0, pts[10, 1] - 0.5, 0.3), (pts[40, 0], pts[40, 1], -2.0)]:
        rw.reset(), pp.reset()
        np.testing.assert_allclose(rw.act(x, y, yaw), pp.act(x, y, yaw), atol=1e-6)


@pytest.mark.parametrize("offset", [0.5, -0.5])
def test_driver_holds_its_offset_on_alphas_side(offset):
    """A frozen offset (correlation time 1e9 s) of +0.5 H drives the car half a lane to the
    left (alpha +0.5, the sign of TORCS's trackPos): a mirrored normal would give -0.5."""
    env = _quiet_env(max_speed_kmh=60.0)
    obs, info = env.reset(seed=0)
    ctrl = CarRandomWalk(env.sim.road.points, env.sim.road.half_width, np.random.default_rng(0),
                         offset_tau=1e9, steer_noise=0.0, speed_cmd_range=(-1.0, -1.0))
    ctrl.offset = offset
    alphas = []
    for _ in range(400):
        obs, _, term, trunc, info = env.step(ctrl.act(*info["pose"]))
        assert not term
        alphas.append(info["alpha"])
    assert np.mean(alphas[200:]) == pytest.approx(offset, abs=0.06)


def test_driver_noise_has_its_stationary_laws():
    rng = np.random.default_rng(1)
    pts = np.stack([np.cos(np.linspace(0, 2 * np.pi, 400, endpoint=False)) * 300,
                    np.sin(np.linspace(0, 2 * np.pi, 400, endpoint=False)) * 300], 1)
    ctrl = CarRandomWalk(pts, 6.0, rng, offset_std=0.3, offset_max=10.0, offset_tau=1.0, steer_noise=0.05,
                         steer_tau=0.2, speed_cmd_range=(-0.5, 0.5), speed_hold=2.0)
    offs, noise, cmds = [], [], []
    for _ in range(40000):
        ctrl.act(300.0, 0.0, math.pi / 2)
        offs.append(ctrl.offset), noise.append(ctrl.noise), cmds.append(ctrl.speed_cmd)
    offs, noise, cmds = map(np.asarray, (offs, noise, cmds))
    assert offs.std() == pytest.approx(0.3, rel=0.06) and noise.std() == pytest.approx(0.05, rel=0.06)
    # AR(1) with exp(-dt / tau): lag-one autocorrelation exp(-0.1) for the offset
    assert np.corrcoef(offs[:-1], offs[1:])[0, 1] == pytest.approx(math.exp(-0.1), abs=0.01)
    assert cmds.min() >= -0.5 and cmds.max() <= 0.5
    changes = np.count_nonzero(np.diff(cmds))  # a redraw with probability 1 - exp(-dt / hold) per step
    assert changes / len(cmds) == pytest.approx(1 - math.exp(-0.1 / 2.0), rel=0.1)
    with pytest.raises(ValueError, match="speed_cmd_range"):
        CarRandomWalk(pts, 6.0, rng, speed_cmd_range=(0.5, -0.5))


# ---------------------------------------------------------------------------------- rollouts
class _CountingEnv:
    """Step t shows pixels = t, speed = t, alpha = t / 100: rows must pair them; episodes end
    (terminated) every 5 steps."""

    def __init__(self):
        self.t = self.resets = 0

    def _obs(self):
        return ({"pixels": np.full((1, 2, 3), self.t % 256, np.uint8), "speed": np.array([float(self.t)], np.float32),
                 "last_action": np.array([self.t, -self.t], np.float32)},
                {"alpha": self.t / 100.0, "beta": -self.t / 100.0, "pose": (0.0, 0.0, 0.0)})

    def reset(self, seed=None, options=None):
        self.resets += 1
        self.t, self.k = self.t + 1, 0
        return self._obs()

    def step(self, action):
        self.t, self.k = self.t + 1, self.k + 1
        obs, info = self._obs()
        return obs, 0.0, self.k == 5, False, info


class _Still:
    def reset(self):
        pass

    def act(self, x, y, yaw):
        return np.zeros(2, np.float32)


def test_drive_pairs_each_image_with_its_own_labels_and_marks_episode_ends():
    rows = drive(_CountingEnv(), _Still(), 13, seed=0, road="r")
    t = rows["speed"]
    np.testing.assert_array_equal(rows["pixels"][:, 0, 0, 0], t)
    np.testing.assert_allclose(rows["alpha"], t / 100.0, atol=1e-12)
    np.testing.assert_allclose(rows["beta"], -t / 100.0, atol=1e-12)
    np.testing.assert_array_equal(rows["last_action"][:, 0], t)
    # episodes of 5 rows (reset state + 4 steps before the 5th step terminates), then a new one
    np.testing.assert_array_equal(rows["episode"], [0] * 5 + [1] * 5 + [2] * 3)
    np.testing.assert_array_equal(np.flatnonzero(rows["done"]), [4, 9, 12])
    assert np.all(np.diff(t)[[0, 1, 2, 3]] == 1) and t[5] == t[4] + 2  # the terminal obs is not a row


def test_record_rollouts_segments_tracks_and_targets():
    env_cfg = OmegaConf.structured(TorcsEnvConfig())
    data = record_rollouts(env_cfg, ["forza", "dirt-2"], 60, [0.0, 0.5], driver=DriverConfig(episode_steps=25),
                           seed=3)
    assert len(data) == 120 and data.pixels.shape == (120, 1, 64, 128) and data.speed_scale == 1 / 100.0
    assert list(dict.fromkeys(data.road)) == ["forza", "dirt-2"]
    assert set(data.bag_id[:60]).isdisjoint(data.bag_id[60:])  # episodes numbered across tracks
    assert np.all(np.diff(data.bag_id) >= 0) and len(np.unique(data.bag_id)) >= 6  # 25-step episodes
    # alpha@0 is the next row's alpha within an episode (names: alpha_t, beta_t, alpha@0, alpha@0.5, ...)
    same = data.bag_id[1:] == data.bag_id[:-1]
    np.testing.assert_allclose(data.targets[:-1, 2][same], data.targets[1:, 0][same], atol=1e-6)
    assert 20 < data.speed.mean() < 100  # km/h
    again = record_rollouts(env_cfg, ["dirt-2"], 60, [0.0, 0.5], driver=DriverConfig(episode_steps=25), seed=4)
    assert torch.equal(again.pixels, data.pixels[60:])  # track k: seed + k, whatever the others


# ------------------------------------------------------------------------- update-to-data ratio
def _algo(**kw):
    base = dict(agent="gvf_ddpg", total_frames=40, warmup=16, capacity=64, batch_size=8, light=True, hidden=[16, 16],
                eval_every=0, eval_max_steps=4, eval_roads=["dirt-4"], log_every=8, checkpoint_every=0,
                num_envs=4, frames_per_batch=8, updates_per_frame=0.25)
    base.update(kw)
    return OmegaConf.structured(DDPGAlgoConfig(**base))


def test_fractional_update_ratio_and_the_saved_predictor(tmp_path):
    from gvfrl.evaluation.predictions import load_predictor, predict
    env = OmegaConf.structured(TorcsEnvConfig(roads=["dirt-2"]))
    tr = OnlineDDPGTrainer(_algo(), env, 0, tmp_path)
    summary = tr.train()
    tr.close()
    # 5 iterations of 8 frames; the replay holds >= 16 from the 2nd on: 4 iterations x (8 x 0.25)
    assert summary["frames"] == 40 and summary["updates"] == 8
    pred = load_predictor(tmp_path / "predictor.pt")
    assert pred.gammas == [0.0, 0.5, 0.9, 0.95, 0.97] and pred.names()[5] == "beta@0"
    g = torch.Generator().manual_seed(0)
    obs = {"pixels": torch.randint(0, 256, (5, 1, 64, 128), dtype=torch.uint8, generator=g).numpy(),
           "speed": (100 * torch.rand(5, 1, generator=g)).numpy(),
           "last_action": (2 * torch.rand(5, 2, generator=g) - 1).numpy()}
    tr.agent.predictor.eval()
    with torch.no_grad():
        want = tr.agent.predictor.module(*(torch.from_numpy(obs[k]) for k in ("pixels", "speed", "last_action")))
    np.testing.assert_allclose(predict(pred, obs), want.numpy(), rtol=1e-5, atol=1e-6)
    assert json.loads((tmp_path / "summary.json").read_text())["finished"]
    # the same predictor rebuilt from the checkpoint alone (export_predictor), frames included
    from gvfrl.agents.ddpg_trainer import export_predictor
    again = torch.load(export_predictor(tmp_path / "checkpoint.pt", tmp_path / "again.pt"), weights_only=False)
    saved = torch.load(tmp_path / "predictor.pt", weights_only=False)
    assert again["frames"] == saved["frames"] == 40 and again["gammas"] == saved["gammas"]
    for k, v in saved["state_dict"].items():
        assert torch.equal(again["state_dict"][k], v), k


def test_predictor_is_refreshed_at_each_checkpoint(tmp_path):
    env = OmegaConf.structured(TorcsEnvConfig(roads=["dirt-2"]))
    tr = OnlineDDPGTrainer(_algo(checkpoint_every=16), env, 0, tmp_path)
    tr.train(max_frames=24)  # checkpoints at 16 and at the stop (24)
    tr.close()
    saved = torch.load(tmp_path / "predictor.pt", weights_only=False)
    assert saved["frames"] == 24 and not (tmp_path / "summary.json").exists()
    for k, v in tr.agent.predictor.state_dict().items():
        assert torch.equal(saved["state_dict"][k], v), k
    lowdim = OnlineDDPGTrainer(_algo(agent="ddpg_lowdim", name="ddpg_lowdim"), env, 0, tmp_path / "low")
    lowdim.train(max_frames=8)
    lowdim.close()
    assert (tmp_path / "low" / "checkpoint.pt").exists() and not (tmp_path / "low" / "predictor.pt").exists()


def test_update_ratio_must_give_whole_updates():
    check_algo_config(_algo(updates_per_frame=0.125))  # 8 x 0.125 = 1
    with pytest.raises(ValueError, match=r"algo.updates_per_frame = 0.3: .*got 2.4"):
        check_algo_config(_algo(updates_per_frame=0.3))
    with pytest.raises(ValueError, match=r"algo.updates_per_frame = 0.0"):
        check_algo_config(_algo(updates_per_frame=0.0))


def test_torcs_long_composes_at_its_budget():
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from gvfrl.train import register_configs
    register_configs()
    conf = str(Path(__file__).resolve().parents[1] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose("train", overrides=["+experiment=torcs_long", "algo=gvf_ddpg_myopic", "seed=1"],
                      return_hydra_config=True)
    a = cfg.algo
    check_algo_config(a)
    assert a.total_frames >= 300_000 and a.name == "gvf_ddpg_myopic" and list(a.gammas) == [0.0]
    assert (a.total_frames - a.warmup) * a.updates_per_frame == 72_500
    assert a.eval_max_steps == 1200 and a.total_frames // a.eval_every == 12
    assert cfg.hydra.sweep.dir == "outputs/torcs_long" and cfg.hydra.sweep.subdir == "gvf_ddpg_myopic/seed1"


# ------------------------------------------------------------------------------ readability
def _readability_cfg(**kw):
    from gvfrl.evaluation.readability_config import ReadabilityConfig
    cfg = OmegaConf.structured(ReadabilityConfig)
    cfg.merge_with(OmegaConf.create(kw))
    return cfg


def test_readability_on_torcs_rollouts_scores_training_and_test_tracks(tmp_path):
    import csv

    from gvfrl.evaluation.readability_run import run_readability
    cfg = _readability_cfg(world="torcs", gammas=[0.0, 0.9], flip=False, steps=5, batch_size=8, fractions=[1.0],
                           plots=False, progress=False, holdout_fraction=0.3, gap_steps=2,
                           torcs={"train_roads": ["forza"], "eval_roads": ["spring", "wheel-2"],
                                  "frames_per_road": 60, "eval_frames_per_road": 30,
                                  "driver": {"episode_steps": 30}})
    summary = run_readability(cfg, tmp_path)
    assert summary["world"] == "torcs" and summary["rows"]["train"] + summary["rows"]["train_heldout"] < 60
    with open(tmp_path / "readability.csv") as f:
        lines = list(csv.DictReader(f))
    assert {(ln["scope"], ln["road"]) for ln in lines} == {
        ("train-heldout", "all"), ("train-heldout", "forza"), ("test", "all"), ("test", "spring"), ("test", "wheel-2")}
    assert {ln["target"] for ln in lines} == {"alpha_t", "beta_t", "alpha@0", "alpha@0.9", "beta@0", "beta@0.9"}
    n = {ln["road"]: int(ln["n"]) for ln in lines if ln["target"] == "alpha_t" and ln["scope"] == "test"}
    assert n == {"all": 60, "spring": 30, "wheel-2": 30}


def test_readability_world_errors_name_the_field():
    from gvfrl.evaluation.readability_config import check_readability_config
    with pytest.raises(ValueError, match=r"readability.dataset = None: world=jackal reads a processed dataset"):
        check_readability_config(_readability_cfg())
    with pytest.raises(ValueError, match=r"readability.world = 'carla': must be one of"):
        check_readability_config(_readability_cfg(world="carla"))
    with pytest.raises(ValueError, match=r"readability.torcs.frames_per_road = 0"):
        check_readability_config(_readability_cfg(world="torcs", torcs={"frames_per_road": 0}))


def test_readability_scores_a_gvf_ddpg_predictor_alone(tmp_path):
    """``fractions=[]`` with a GVF-DDPG ``predictor.pt``: only the GVF is scored, and its
    correlation is the hand-computed one of its predictions with the rollouts' returns."""
    import csv

    from gvfrl.agents.ddpg_networks import make_gvf_modules
    from gvfrl.evaluation.predictions import load_predictor, predict
    from gvfrl.evaluation.readability_run import run_readability
    torch.manual_seed(0)
    module = make_gvf_modules(64, 128, 4, speed_scale=0.01, light=True)[0]
    path = tmp_path / "predictor.pt"
    torch.save({"state_dict": module.state_dict(), "n_phi": 4, "gammas": [0.0, 0.9], "light": True,
                "image_hw": [64, 128], "speed_scale": 0.01}, path)
    torcs = {"train_roads": ["forza"], "eval_roads": ["spring"], "frames_per_road": 40, "eval_frames_per_road": 50,
             "driver": {"episode_steps": 1200}, "seed": 5}
    cfg = _readability_cfg(world="torcs", gammas=[0.0, 0.9], flip=False, fractions=[], gvf_predictor=str(path),
                           plots=True, progress=False, holdout_fraction=0.3, gap_steps=2, torcs=torcs)
    run_readability(cfg, tmp_path / "out")
    with open(tmp_path / "out" / "readability.csv") as f:
        lines = list(csv.DictReader(f))
    assert {ln["model"] for ln in lines} == {"gvf"} and (tmp_path / "out" / "readability.png").exists()
    got = next(float(ln["corr"]) for ln in lines
               if (ln["scope"], ln["road"], ln["target"]) == ("test", "spring", "beta@0"))
    rows = record_rollouts(OmegaConf.structured(TorcsEnvConfig()), ["spring"], 50, [0.0, 0.9],
                           driver=DriverConfig(episode_steps=1200), seed=5 + 1000)
    phi = predict(load_predictor(path), {"pixels": rows.pixels.numpy(), "speed": rows.speed.numpy(),
                                         "last_action": rows.last_action.numpy()})
    beta0 = rows.targets[:, 4].numpy()  # alpha_t, beta_t, alpha@0, alpha@0.9, beta@0, beta@0.9
    ok = rows.valid[:, 4].numpy()
    assert got == pytest.approx(np.corrcoef(phi[ok, 2], beta0[ok])[0, 1], abs=1e-4)
    with pytest.raises(ValueError, match="an empty list only scores a gvf_predictor"):
        from gvfrl.evaluation.readability_config import check_readability_config
        check_readability_config(_readability_cfg(world="torcs", fractions=[]))
