"""The closed-loop runner: reproducibility, parallel = serial, emergency stop, speed clipping,
and pure pursuit laps of every test road."""

import math

import numpy as np
import pytest
from omegaconf import OmegaConf

from gvfrl.evaluation.config import (EvaluateConfig, GridConfig, LocalizationNoiseConfig,
                                     PurePursuitPolicyConfig, TEST_ROADS)
from gvfrl.evaluation.policies import PurePursuitPolicy
from gvfrl.evaluation.runner import RunSpec, make_grid, run_grid, run_one, run_seed


def _cfg(**kw):
    policy = kw.pop("policy", PurePursuitPolicyConfig())
    return OmegaConf.structured(EvaluateConfig(policy=policy, progress=False, **kw))


def test_run_reproduces_exactly_under_a_seed():
    # actuation noise and image effects on, pose noise on: every random stream must repeat
    pol = PurePursuitPolicyConfig(localization=LocalizationNoiseConfig(enabled=True))
    spec = RunSpec("PP", "complex", "cw", 0.4, 8.0)
    a = run_one(_cfg(policy=pol, seed=7), spec)
    b = run_one(_cfg(policy=pol, seed=7), spec)
    c = run_one(_cfg(policy=pol, seed=8), spec)
    assert a.seed == b.seed == run_seed(7, spec.name) != c.seed
    for k in a.trace:
        np.testing.assert_array_equal(a.trace[k], b.trace[k])
    assert a.metrics == b.metrics
    assert not np.array_equal(a.trace["x"], c.trace["x"])


def test_parallel_grid_equals_serial_and_keeps_order():
    cfg = _cfg(duration_s=3.0, grid=GridConfig(roads=["oval", "complex-D"], max_speeds=[0.4],
                                               directions=["ccw", "cw"]))
    specs = make_grid(cfg)
    assert [s.name for s in specs] == ["PP-0.4-CCW__oval", "PP-0.4-CW__oval",
                                       "PP-0.4-CCW__complex-D", "PP-0.4-CW__complex-D"]
    serial = run_grid(cfg, workers=1)
    parallel = run_grid(cfg, workers=2)
    for s, p, spec in zip(serial, parallel, specs):
        assert s.spec == p.spec == spec
        for k in s.trace:
            np.testing.assert_array_equal(s.trace[k], p.trace[k])


def test_default_grid_is_the_papers():
    specs = make_grid(_cfg())
    assert len(specs) == 6 * 2 * 2
    assert {s.road for s in specs} == set(TEST_ROADS)
    assert {s.max_speed for s in specs} == {0.25, 0.4}
    assert {s.direction for s in specs} == {"ccw", "cw"}
    assert all(s.duration_s == 300.0 for s in specs)
    assert specs[0].experiment == "PP-0.4-CCW" and RunSpec(
        "GVF-BCQ", "oval-D", "ccw", 0.4, 1).experiment == "GVF-BCQ-0.4-CCW-D"


@pytest.mark.parametrize("field,value,match", [
    ("roads", ["nowhere"], "grid.roads.*nowhere"),
    ("directions", ["up"], "grid.directions"),
    ("max_speeds", [0.0], "grid.max_speeds"),
])
def test_bad_grid_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        make_grid(_cfg(grid=GridConfig(**{field: value})))


class _HardLeft:
    """Steers hard left (0.8 rad) at a too-high speed command: drives out of the lane."""

    def reset(self, env):
        pass

    def act(self, obs, info):
        return np.array([0.8, 10.0])


def test_leaving_the_lane_is_an_emergency_stop():
    spec = RunSpec("LEFT", "rectangle_round", "ccw", 0.4, 20.0)
    res = run_one(_cfg(), spec, policy=_HardLeft())
    tr = res.trace
    assert res.metrics.left_lane is True
    n = len(tr["t"])
    assert n < 200  # ended long before 20 s
    assert res.stop_time_s == pytest.approx(n * 0.1)
    assert res.metrics.duration_s == pytest.approx(res.stop_time_s)
    # the stop is the first step beyond the lane edge (unclipped |alpha| > 1)
    assert abs(tr["track_pos"][-1]) > 1.0
    assert np.all(np.abs(tr["track_pos"][:-1]) <= 1.0)
    assert np.all(tr["steer"] == np.float32(0.8)) and np.all(tr["target_speed"] == np.float32(0.4))


def test_speed_command_clipped_at_max_speed():
    spec = RunSpec("FAST", "oval", "ccw", 0.25, 10.0)
    res = run_one(_cfg(), spec, policy=PurePursuitPolicy(speed=1.0))
    tr = res.trace
    assert np.all(tr["cmd_speed"] == np.float32(1.0))
    assert np.all(tr["target_speed"] == np.float32(0.25))
    assert tr["speed"].max() <= 0.25 + 0.02  # the vehicle tracks the clipped command
    assert res.metrics.jerk1_speed == 0.0


@pytest.mark.parametrize("road", ["rectangle_round", "oval", "complex"])
def test_pure_pursuit_laps_every_test_road_without_near_out_of_lane(road):
    from gvfrl.sim.worlds import load_world
    length = load_world("jackal", road).road.length
    for speed in (0.25, 0.4):
        for direction in ("ccw", "cw"):
            spec = RunSpec("PP", road, direction, speed, length / speed * 1.1 + 4.0)
            res = run_one(_cfg(), spec)
            m = res.metrics
            assert not m.left_lane, spec
            assert res.laps >= 1.0, (spec, res.laps)
            assert m.near_out_of_lane == 0.0, spec
            assert m.avg_abs_alpha < 0.1, spec
            assert 0.9 * speed < m.avg_speed <= speed + 0.01
            assert m.reward_per_s > 0.8 * 10 * speed * (1 - 0.1)


def test_serial_grid_applies_and_restores_policy_torch_threads(monkeypatch):
    """policy.torch_threads holds in the serial path too, and the caller's setting returns."""
    import torch
    import gvfrl.evaluation.runner as runner

    monkeypatch.setattr(runner, "run_one", lambda cfg, spec: torch.get_num_threads())
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        cfg = OmegaConf.create({"policy": {"torch_threads": 1}, "progress": False})
        specs = [RunSpec("A", "oval", "ccw", 0.4, 1.0), RunSpec("B", "oval", "cw", 0.4, 1.0)]
        assert run_grid(cfg, specs, workers=1) == [1, 1]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


class _VaryingOverLimit:
    """Pure pursuit steering plus a jolt every 7th step beyond the steering box, and a speed
    command that varies between 0.3 and 0.9 m/s: above the run's 0.25 m/s limit most of the
    time, below it some of the time."""

    def __init__(self):
        self.pp, self.k = PurePursuitPolicy(), 0

    def reset(self, env):
        self.pp.reset(env)
        self.k = 0

    def act(self, obs, info):
        steer, _ = self.pp.act(obs, info)
        self.k += 1
        jolt = 2.5 * (-1) ** (self.k // 7) if self.k % 7 == 0 else 0.0
        return np.array([steer + jolt, 0.6 + 0.3 * math.sin(0.9 * self.k) - (self.k % 11 == 0) * 0.5])


def test_metrics_are_computed_from_the_applied_action():
    """The run's jerks come from the clipped (applied) action, not from the raw command."""
    from gvfrl.evaluation.metrics import run_metrics

    spec = RunSpec("VARY", "oval", "ccw", 0.25, 8.0)
    res = run_one(_cfg(), spec, policy=_VaryingOverLimit())
    tr = res.trace
    assert not res.metrics.left_lane
    # the trace's applied columns are the command clipped to the action box
    np.testing.assert_array_equal(tr["target_speed"], np.float32(np.clip(tr["cmd_speed"], 0, 0.25)))
    np.testing.assert_array_equal(tr["steer"],
                                  np.float32(np.clip(tr["cmd_steer"], -math.pi / 2, math.pi / 2)))
    assert (tr["cmd_speed"] > 0.25).mean() > 0.5 and (tr["cmd_speed"] < 0.25).any()
    assert (np.abs(tr["cmd_steer"]) > math.pi / 2).any()

    def metrics_of(steer, speed):
        return run_metrics(tr["reward"], tr["speed"], tr["alpha"], tr["beta"],
                           np.stack([steer, speed], 1), hz=10.0, left_lane=res.metrics.left_lane)

    applied = metrics_of(tr["steer"], tr["target_speed"])
    raw = metrics_of(tr["cmd_steer"], tr["cmd_speed"])
    assert res.metrics == applied
    for name in ("jerk1_steer", "jerk2_steer", "jerk1_speed", "jerk2_speed"):
        assert getattr(raw, name) > 1.5 * getattr(applied, name) > 0, name
