"""Evaluation policies: localization error statistics, adapters and the registry."""

import functools
import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule
from torch import nn

from gvfrl.envs import JackalLaneEnv
from gvfrl.evaluation.config import (CheckpointPolicyConfig, EvaluateConfig, MPCPolicyConfig,
                                     PurePursuitPolicyConfig)
from gvfrl.evaluation.policies import (DrivingPolicy, LocalizationNoise, MPCPolicy,
                                       PurePursuitPolicy, TensorDictPolicy, make_policy)


def _cfg(policy):
    return OmegaConf.structured(EvaluateConfig(policy=policy))


def test_localization_noise_matches_gauss_markov_moments():
    # e_t = b_t + j_t with b a Gauss-Markov process (phi = exp(-dt/tau)) and j white:
    # Var(e) = sigma^2 + J^2 and Var(e_{t+1} - e_t) = 2 sigma^2 (1 - phi) + 2 J^2
    sigma, J, tau, dt = 0.04, 0.02, 2.0, 0.1
    noise = LocalizationNoise(sigma, tau, J, 0.03, 0.01, dt=dt, seed=3)
    n = 100_000
    e = np.stack([noise(np.zeros(3)) for _ in range(n)])
    phi = math.exp(-dt / tau)
    assert e[:, :2].var(0) == pytest.approx([sigma**2 + J**2] * 2, rel=0.1)
    d = np.diff(e[:, :2], axis=0)
    assert d.var(0) == pytest.approx([2 * sigma**2 * (1 - phi) + 2 * J**2] * 2, rel=0.05)
    assert e[:, 2].var() == pytest.approx(0.03**2 + 0.01**2, rel=0.1)
    assert abs(e[:, :2].mean()) < 0.005


def test_localization_noise_reproducible_and_switchable():
    a = LocalizationNoise(seed=5)
    seq1 = [a([1.0, 2.0, 0.5]) for _ in range(20)]
    a.reset()
    seq2 = [a([1.0, 2.0, 0.5]) for _ in range(20)]
    np.testing.assert_array_equal(seq1, seq2)
    off = LocalizationNoise(enabled=False)
    np.testing.assert_array_equal(off([1.0, 2.0, 0.5]), [1.0, 2.0, 0.5])
    # the yaw estimate stays wrapped to [-pi, pi)
    big = LocalizationNoise(yaw_bias_std=0.5, seed=1)
    assert all(-math.pi <= big([0, 0, math.pi - 1e-3])[2] < math.pi for _ in range(200))
    with pytest.raises(ValueError, match="jitter_std"):
        LocalizationNoise(jitter_std=-1)


def test_pure_pursuit_policy_from_registry_follows_env_speed():
    env = JackalLaneEnv(road="oval", max_speed=0.25, time_limit=5)
    pol = make_policy(_cfg(PurePursuitPolicyConfig()), env)
    assert isinstance(pol, PurePursuitPolicy) and isinstance(pol, DrivingPolicy)
    obs, info = env.reset(seed=0)
    pol.reset(env)
    a = pol.act(obs, info)
    assert a.shape == (2,) and a[1] == pytest.approx(0.25)
    # starting on the centreline, aligned: the target is almost straight ahead
    assert abs(a[0]) < 0.3


class _RecordingController:
    def __init__(self, waypoints, speed, gain=1.0):
        self.waypoints, self.speed, self.gain, self.poses = waypoints, speed, gain, []

    def reset(self):
        self.poses.clear()

    def __call__(self, pose):
        self.poses.append(np.array(pose))
        return [self.gain * 0.01, self.speed]


def test_mpc_adapter_feeds_noisy_pose_and_options():
    env = JackalLaneEnv(road="oval", max_speed=0.4, time_limit=5)
    noise = LocalizationNoise(bias_std=0.05, jitter_std=0.0, yaw_bias_std=0.0,
                              yaw_jitter_std=0.0, bias_tau_s=1e6, seed=2)
    pol = MPCPolicy(noise, options={"gain": 3.0}, factory=_RecordingController)
    obs, info = env.reset(seed=0)
    pol.reset(env)
    np.testing.assert_array_equal(pol.controller.waypoints, env.road.points)
    a = pol.act(obs, info)
    assert a.dtype == np.float32 and a[0] == pytest.approx(0.03) and a[1] == pytest.approx(0.4)
    x, y, yaw = pol.controller.poses[0]
    err = np.array([x, y]) - info["pose"][:2]
    # a constant bias (tau huge) with no jitter: the error equals the drawn bias
    np.testing.assert_allclose(err, np.random.default_rng(2).standard_normal(3)[:2] * 0.05,
                               atol=1e-12)
    assert yaw == pytest.approx(info["pose"][2])


def test_real_mpc_laps_the_oval_with_localization_error():
    """gvfrl.control.mpc through the adapter, the idealised MPC (calibrated model, a pose
    every step with the Gauss-Markov error on), 0.25 m/s: one lap, in lane."""
    from gvfrl.evaluation.config import LocalizationNoiseConfig
    from gvfrl.evaluation.runner import RunSpec, run_one
    from gvfrl.sim.worlds import load_world
    length = load_world("jackal", "oval").road.length
    ideal = LocalizationNoiseConfig(update_interval_s=None, latency_s=[0.0, 0.0],
                                    map_error_std=0.0, map_error_yaw_std=0.0, bias_std=0.04,
                                    jitter_std=0.02)
    cfg = _cfg(MPCPolicyConfig(options={"weights": {"position": 10.0}}, calibrate_slip=True,
                               localization=ideal))
    res = run_one(cfg, RunSpec("MPC", "oval", "ccw", 0.25, length / 0.25 + 6.0))
    assert not res.metrics.left_lane and res.laps >= 1.0
    assert res.metrics.avg_abs_alpha < 0.4
    assert np.all(res.trace["target_speed"] <= 0.25)
    with pytest.raises(ValueError, match=r"policy.options: unknown MPC option\(s\) \['horizn'\]"):
        run_one(_cfg(MPCPolicyConfig(options={"horizn": 3})), RunSpec("MPC", "oval", "ccw",
                                                                      0.25, 1.0))


def test_mpc_internal_type_error_is_not_reported_as_an_option(monkeypatch):
    """A TypeError raised inside the controller surfaces as itself, not as policy.options."""
    import gvfrl.control.mpc as mpc
    from gvfrl.evaluation.runner import RunSpec, run_one

    @functools.wraps(mpc.MPCController.__init__)  # same signature
    def broken_init(self, *args, **kwargs):
        raise TypeError("internal failure")

    monkeypatch.setattr(mpc.MPCController, "__init__", broken_init)
    with pytest.raises(TypeError, match="internal failure"):
        run_one(_cfg(MPCPolicyConfig(options={})), RunSpec("MPC", "oval", "ccw", 0.25, 1.0))


def test_mpc_registry_entry_uses_config_noise():
    pcfg = MPCPolicyConfig()
    env = JackalLaneEnv(road="oval", max_speed=0.4, time_limit=5)
    pol = make_policy(_cfg(pcfg), env, seed=9)
    assert isinstance(pol, MPCPolicy)
    per_scan = pol.noise.scan_error  # the scan-matching sensor's per-scan error
    assert per_scan.sigma[0] == pytest.approx(pcfg.localization.bias_std)
    scan_dt = sum(pcfg.localization.update_interval_s) / 2  # it advances once per scan
    assert per_scan.phi == pytest.approx(math.exp(-scan_dt / pcfg.localization.bias_tau_s))


class _Head(nn.Module):
    """action = [0.5 * last steer + 0.1 * mean pixel / 255, speed + 0.2]."""

    def forward(self, pixels, speed, last_action):
        steer = 0.5 * last_action[..., :1] + 0.1 * pixels.float().mean((-3, -2, -1))[..., None] / 255
        return torch.cat([steer, speed + 0.2], -1)


def _actor():
    return TensorDictModule(_Head(), in_keys=["pixels", "speed", "last_action"],
                            out_keys=["action"])


def test_tensordict_policy_builds_batch_of_one_and_reads_action():
    env = JackalLaneEnv(road="oval", max_speed=0.4, time_limit=5)
    pol = TensorDictPolicy(_actor())
    obs, info = env.reset(seed=0)
    obs["last_action"] = np.array([0.2, 0.3], np.float32)
    pol.reset(env)
    td = pol.to_tensordict(obs)
    assert td.batch_size == torch.Size([1])
    assert td["pixels"].dtype == torch.uint8 and td["pixels"].shape == (1, 1, 60, 120)
    assert td["speed"].shape == (1, 1) and td["last_action"].shape == (1, 2)
    a = pol.act(obs, info)
    expect_steer = 0.5 * 0.2 + 0.1 * obs["pixels"].astype(np.float64).mean() / 255
    assert a[0] == pytest.approx(expect_steer, rel=1e-5)
    assert a[1] == pytest.approx(float(obs["speed"][0]) + 0.2, rel=1e-6)
    with pytest.raises(KeyError, match="pixels"):
        pol.to_tensordict({"speed": obs["speed"]})


def test_checkpoint_policy_loads_a_pickled_actor(tmp_path):
    path = tmp_path / "actor.pt"
    torch.save(_actor(), path)
    env = JackalLaneEnv(road="oval", max_speed=0.4, time_limit=5)
    pol = make_policy(_cfg(CheckpointPolicyConfig(path=str(path))), env)
    assert isinstance(pol, TensorDictPolicy)
    obs, info = env.reset(seed=0)
    pol.reset(env)
    assert pol.act(obs, info)[1] == pytest.approx(0.2)  # speed 0 at the start
    with pytest.raises(FileNotFoundError, match="policy.path"):
        make_policy(_cfg(CheckpointPolicyConfig(path=str(tmp_path / "none.pt"))), env)
    with pytest.raises(ValueError, match="policy.loader"):
        make_policy(_cfg(CheckpointPolicyConfig(path=str(path), loader="nocolon")), env)


def test_unknown_policy_name_is_refused():
    cfg = OmegaConf.create({"policy": {"name": "teleport"}})
    with pytest.raises(ValueError, match="policy.name.*teleport"):
        make_policy(cfg, None)


def test_saved_gvf_bcq_policy_drives_in_the_runner(tmp_path):
    """A policy.pt of gvfrl.agents.offline.save_policy (untrained nets) plugs into the runner."""
    from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer, save_policy
    from gvfrl.evaluation.runner import RunSpec, run_one
    from gvfrl.modules.networks import make_gvf_predictor

    n_phi = 8
    trainer = BCQTrainer(BCQTrainConfig(hidden=32, num_action_samples=4), sampler=None,
                         state_dim=n_phi + 3)
    predictor = make_gvf_predictor(60, 120, n_phi, light=True)
    path = save_policy(tmp_path / "policy.pt", "gvf_bcq", trainer, predictor,
                       {"n_phi": n_phi, "light": True, "image_hw": (60, 120)})
    cfg = _cfg(CheckpointPolicyConfig(path=str(path), num_samples=4))
    spec = RunSpec("GVF-BCQ", "oval", "ccw", 0.25, 1.5)
    a = run_one(cfg, spec)
    b = run_one(cfg, spec)
    for k in a.trace:  # torch sampling reseeded per run: the run repeats exactly
        np.testing.assert_array_equal(a.trace[k], b.trace[k])
    assert len(a.trace["t"]) == 15 or a.metrics.left_lane
    # BCQ's actions lie in its box (steer +-pi/2, speed 0.1..0.6), then clipped at 0.25 m/s
    assert np.all(np.abs(a.trace["cmd_steer"]) <= math.pi / 2 + 1e-6)
    assert np.all((a.trace["cmd_speed"] >= 0.1 - 1e-6) & (a.trace["cmd_speed"] <= 0.6 + 1e-6))
    np.testing.assert_allclose(a.trace["target_speed"],
                               np.minimum(a.trace["cmd_speed"], 0.25), rtol=1e-6)


def test_mpc_calibrated_for_the_test_carpet_slip():
    """calibrate_slip: on carpet_b the MPC's gain is scaled by 1 - slip at its reference speed,
    and with the true pose it tracks the rounded rectangle's centre closely (a gross model
    error would not)."""
    from gvfrl.evaluation.runner import RunSpec, run_one
    env = JackalLaneEnv(road="rectangle_round", max_speed=0.4, time_limit=5)
    pol = MPCPolicy(None, options={"max_yaw_rate": 3.0}, calibrate_slip=True)
    env.reset(seed=0)
    pol.reset(env)
    keep = 1.0 - env.sim.vehicle.slip(0.4)
    assert pol.controller.yaw_rate_per_steer == pytest.approx(2.0 * keep)
    assert pol.controller.max_yaw_rate == pytest.approx(3.0 * keep)
    from gvfrl.evaluation.config import LocalizationNoiseConfig
    cfg = _cfg(MPCPolicyConfig(calibrate_slip=True,
                               localization=LocalizationNoiseConfig(enabled=False)))
    res = run_one(cfg, RunSpec("MPC", "rectangle_round", "cw", 0.4, 40.0))
    assert not res.metrics.left_lane
    assert res.metrics.avg_abs_alpha < 0.1 and res.metrics.near_out_of_lane == 0.0
