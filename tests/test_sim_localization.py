"""The MPC's conditions (issue 13): scan-matching localization (latency, rate below 10 Hz,
repeatable map error) and the carpet slip its nominal model ignores."""

import math

import numpy as np
import pytest
from omegaconf import OmegaConf

from gvfrl.envs import JackalLaneEnv
from gvfrl.evaluation.config import EvaluateConfig, LocalizationNoiseConfig, MPCPolicyConfig
from gvfrl.evaluation.policies import (LocalizationNoise, MPCPolicy, localization_from_config,
                                       make_policy)
from gvfrl.sim.localization import MapError, ScanMatchLocalization
from gvfrl.sim.surfaces import SURFACES
from gvfrl.sim.vehicles import Jackal, JackalParams


def _straight(t, v=0.5):
    """True pose at time t: straight along x at v m/s."""
    return np.array([v * t, 0.2, 0.0])


def test_latency_delays_the_pose_by_the_configured_time():
    dt, interval, lat = 0.1, 0.13, 0.25  # scans off the control grid: interpolated
    loc = ScanMatchLocalization(dt, (interval, interval), (lat, lat))
    for k in range(200):
        t = k * dt
        got = loc(_straight(t))
        if t < lat:  # before the first scan arrives: the initial pose
            np.testing.assert_allclose(got, _straight(0.0))
            continue
        # the newest scan delivered by now: scans at 0, 0.13, 0.26, ...; delivered lat later
        n = math.floor((t - lat) / interval + 1e-9)
        ts = n * interval
        np.testing.assert_allclose(got, _straight(ts), atol=1e-9)
        assert lat - 1e-9 <= loc.age < lat + interval + 1e-9


def test_random_latency_stays_in_its_range_and_deliveries_keep_order():
    loc = ScanMatchLocalization(0.1, (0.12, 0.3), (0.1, 0.3), seed=4)
    last_ts = -1.0
    for k in range(3000):
        got = loc(_straight(k * 0.1))
        ts = got[0] / 0.5
        assert ts >= last_ts - 1e-9  # never an older pose after a newer one
        last_ts = ts
        if k * 0.1 > 1.0:
            assert 0.1 - 1e-9 <= loc.age <= 0.3 + 0.3 + 1e-9
    ages = []
    loc.reset()
    for k in range(3000):
        loc(_straight(k * 0.1))
        ages.append(loc.age)
    # mean age = mean latency + mean wait to the next delivery (bounded by one scan interval)
    assert 0.2 < np.mean(ages[20:]) < 0.2 + 0.21 + 0.05


def test_update_rate_is_below_10_hz_and_irregular():
    loc = ScanMatchLocalization(0.1, (0.12, 0.3), (0.1, 0.3), seed=1)
    received = []
    for k in range(6000):  # 600 s
        received.append(loc(_straight(k * 0.1))[0])
    gaps = np.diff(loc.scan_times)
    assert gaps.min() >= 0.12 - 1e-9 and gaps.max() <= 0.3 + 1e-9
    rate = len(loc.scan_times) / 600.0
    assert rate == pytest.approx(1 / 0.21, rel=0.03) and rate < 10
    assert gaps.std() > 0.04  # irregular (uniform on [0.12, 0.3]: std 0.052)
    # the controller sees a new pose at most once per scan, and often holds one for 2+ steps
    changes = np.count_nonzero(np.diff(received))
    assert changes <= len(loc.scan_times) and changes < 0.6 * len(received)
    # the idealised sensor: a new, undelayed pose every step
    ideal = ScanMatchLocalization(0.1, None, (0.0, 0.0))
    for k in range(50):
        np.testing.assert_allclose(ideal(_straight(k * 0.1)), _straight(k * 0.1))


def test_map_error_is_repeatable_at_the_same_place_and_has_its_statistics():
    a, b = MapError.for_map("oval"), MapError.for_map("oval")
    other = MapError.for_map("complex")
    p = (1.3, -0.7)
    np.testing.assert_array_equal(a(*p), b(*p))  # same map, same place: same error
    assert np.abs(a(*p) - other(*p)).max() > 1e-4
    rng = np.random.default_rng(0)
    pts = rng.uniform(-30, 30, (20000, 2))
    e = np.stack([a(x, y) for x, y in pts])
    assert e[:, :2].std(0) == pytest.approx([0.03, 0.03], rel=0.12)
    assert e[:, 2].std() == pytest.approx(0.02, rel=0.12)
    # correlated over a few cm, independent over metres (Gaussian correlation, length 0.6 m)
    near = np.stack([a(x + 0.05, y) for x, y in pts[:4000]])
    far = np.stack([a(x + 3.0, y) for x, y in pts[:4000]])
    assert np.corrcoef(e[:4000, 0], near[:, 0])[0, 1] > 0.95
    # (a finite sum of 128 waves: the sample correlation at 3 m fluctuates by ~1/sqrt(128))
    assert abs(np.corrcoef(e[:4000, 0], far[:, 0])[0, 1]) < 0.25


def test_localization_error_repeats_when_the_robot_passes_the_same_place():
    """Two laps of a circle: the map part of the error is the same at the same place, the
    per-scan part is not."""
    m = MapError.for_map("circle")
    exact = ScanMatchLocalization(0.1, None, (0.0, 0.0), map_error=m)
    noisy = ScanMatchLocalization(0.1, None, (0.0, 0.0), map_error=m,
                                  scan_error=LocalizationNoise(0.02, 5.0, 0.01, dt=0.1, seed=2))
    n = 100  # steps per lap
    lap = [np.array([1.6 * math.cos(2 * math.pi * k / n), 1.6 * math.sin(2 * math.pi * k / n),
                     2 * math.pi * k / n + math.pi / 2]) for k in range(n)]
    e1 = [exact(p) - p for p in lap]
    e2 = [exact(p) - p for p in lap]
    for a, b in zip(e1, e2):
        for e in (a, b):
            e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert np.abs(np.array(e1)[:, :2]).max() > 0.01
    f1 = np.array([noisy(p)[:2] - p[:2] for p in lap])
    f2 = np.array([noisy(p)[:2] - p[:2] for p in lap])
    assert np.abs(f1 - f2).mean() > 0.005  # the non-repeatable part differs between laps


def _cfg(**kw):
    return OmegaConf.structured(LocalizationNoiseConfig(**kw))


def test_localization_config_builds_the_sensor_or_refuses():
    real = localization_from_config(_cfg(), 0.1, 3, "oval")
    assert isinstance(real, ScanMatchLocalization)
    assert real.interval == (0.12, 0.3) and real.latency == (0.1, 0.3)
    assert real.map_error.std == (0.03, 0.02)
    # the per-scan bias advances per scan (mean interval 0.21 s)
    assert real.scan_error.phi == pytest.approx(math.exp(-0.21 / 5.0))
    ideal = localization_from_config(_cfg(update_interval_s=None, latency_s=[0, 0],
                                          map_error_std=0, map_error_yaw_std=0), 0.1, 3, "oval")
    assert isinstance(ideal, LocalizationNoise)
    assert localization_from_config(_cfg(enabled=False), 0.1, 3, "oval") is None
    with pytest.raises(ValueError, match="latency_s"):
        localization_from_config(_cfg(latency_s=[0.3, 0.1]), 0.1, 3, "oval")
    with pytest.raises(ValueError, match="update_interval_s"):
        localization_from_config(_cfg(update_interval_s=[0.1]), 0.1, 3, "oval")


@pytest.mark.parametrize("carpet", ["carpet_a", "carpet_b"])
def test_slip_grows_with_speed_and_the_nominal_model_misses_it(carpet):
    """The nominal unicycle (omega = 2 rad/s per rad of steer) against the simulated Jackal:
    they differ by exactly the carpet's slip at that speed."""
    surf = SURFACES[carpet]
    steer = 0.2
    rates = []
    for target in (0.1, 0.3, 0.6):
        j = Jackal(JackalParams(speed_noise=0, yaw_noise=0), surf.yaw_slip, surf.yaw_slip_per_speed)
        for _ in range(60):
            j.step(steer, target, None)
        v = target * math.cos(steer)
        assert j.v == pytest.approx(v, abs=1e-6)
        nominal = 2.0 * steer
        slip = surf.yaw_slip + surf.yaw_slip_per_speed * v
        assert j.slip(v) == pytest.approx(slip)
        assert 1 - j.omega / nominal == pytest.approx(slip, abs=1e-6)
        rates.append(j.omega)
    assert rates[0] > rates[1] > rates[2]  # the same steer turns less at speed


def test_carpets_slip_differently():
    a, b = SURFACES["carpet_a"], SURFACES["carpet_b"]
    for v in (0.0, 0.25, 0.4):
        assert b.yaw_slip + b.yaw_slip_per_speed * v > a.yaw_slip + a.yaw_slip_per_speed * v


def test_mpc_model_is_nominal_unless_calibrated():
    env = JackalLaneEnv(road="rectangle_round", max_speed=0.4, time_limit=5)
    env.reset(seed=0)
    pol = MPCPolicy(None, options={"max_yaw_rate": 3.0})
    pol.reset(env)
    assert pol.controller.yaw_rate_per_steer == pytest.approx(2.0)  # the appendix's MPC
    cal = MPCPolicy(None, options={"max_yaw_rate": 3.0}, calibrate_slip=True)
    cal.reset(env)
    keep = 1.0 - env.sim.vehicle.slip(0.4)
    assert keep == pytest.approx(1 - (0.22 + 0.30 * 0.4))
    assert cal.controller.yaw_rate_per_steer == pytest.approx(2.0 * keep)
    assert cal.controller.max_yaw_rate == pytest.approx(3.0 * keep)
    # the registry's default is the real robot's MPC: scan-matching localization, nominal model
    p = make_policy(OmegaConf.structured(EvaluateConfig(policy=MPCPolicyConfig())), env)
    assert isinstance(p.noise, ScanMatchLocalization) and not p.calibrate_slip
    assert p.controller is None
    p.reset(env)
    assert p.controller.horizon == 5 and p.controller.yaw_rate_per_steer == pytest.approx(2.0)
