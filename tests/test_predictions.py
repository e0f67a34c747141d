"""The prediction check (gvfrl.evaluation.gvf_truth / predictions, python -m
gvfrl.evaluate_predictions): the Monte Carlo GVF estimator against closed-form answers and
against the serial simulator, and the app end to end on a tiny config."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from gvfrl.evaluation.gvf_truth import (SimState, horizon_for, monte_carlo_gvf,
                                        monte_carlo_gvf_in_sim, truncation_bound)
from gvfrl.gvf.policies import LastActionGaussian
from gvfrl.sim.road import Road, resample_closed
from gvfrl.sim.vehicles import JackalParams

CONF = str(Path(__file__).resolve().parents[1] / "conf")
GAMMAS = [0.0, 0.5, 0.9, 0.95]
H = 0.38  # half lane width (m)
T = 0.1  # control period (s)
LOW, HIGH = [-math.pi / 2, 0.0], [math.pi / 2, 0.6]


def straight_road() -> Road:
    """A 10 m x 6 m rectangle driven counter-clockwise: its first edge is the x axis, +x."""
    pts = resample_closed(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]]), 0.01)
    return Road(pts, H, "straight")


def straight_state(road, y0: float, theta: float, v: float) -> SimState:
    """At x = 1 m, y0 m left of the centre, heading theta rad from the road, moving at v m/s
    with the last action "straight on at v" (steer 0 keeps omega 0 and the speed at v)."""
    index = int(road.nearest_index(np.array([[1.0, y0]]))[0])
    return SimState(1.0, y0, theta, v, 0.0, index, (0.0, v))


def closed_form(a: float, b: float, beta: float, gammas, K: int, scale: bool = True,
                stop: int | None = None) -> np.ndarray:
    """[alpha@g.., beta@g..] for alpha_i = a + b (i + 1) and beta_i = beta (i = 0..K-1), the
    sum ending after term ``stop`` (termination) if given; closed-form geometric sums."""
    out = []
    n = K if stop is None else stop + 1
    for cum in ("alpha", "beta"):
        for g in gammas:
            s0 = (1 - g ** n) / (1 - g)  # sum g^i, i < n
            s1 = (1 - (n + 1) * g ** n + n * g ** (n + 1)) / (1 - g) ** 2  # sum (i+1) g^i
            val = a * s0 + b * s1 if cum == "alpha" else beta * s0
            out.append((1 - g) * val if scale else val)
    return np.array(out)


def run_straight(y0, theta, v, *, scale=True, terminate=False, horizon=None):
    road = straight_road()
    st = straight_state(road, y0, theta, v)
    return monte_carlo_gvf(road, [st, st], gammas=GAMMAS, tau=[0.0, 0.0], n_rollouts=2,
                           action_low=LOW, action_high=HIGH, rng=np.random.default_rng(0),
                           actuation_noise=False, scale_cumulant=scale,
                           terminate_off_lane=terminate, horizon=horizon)


def test_horizon_and_truncation_bound():
    assert horizon_for([0.0, 0.5, 0.9, 0.95], 1e-3) == 135  # 0.95^135 <= 1e-3 < 0.95^134
    assert 0.95 ** 135 <= 1e-3 < 0.95 ** 134
    assert horizon_for([0.0], 1e-3) == 1
    tail = truncation_bound([0.5, 0.9], 10)
    np.testing.assert_allclose(tail, [0.5 ** 10, 0.9 ** 10, math.pi / 2 * 0.5 ** 10,
                                      math.pi / 2 * 0.9 ** 10])
    with pytest.raises(ValueError, match="gamma"):
        horizon_for([1.0])


def test_straight_road_keep_last_action_matches_closed_form():
    """Straight road, tau = keep the last action exactly, no actuation noise: the vehicle
    drifts across the lane at v sin(theta) m/s, so alpha_i = (y0 + v T (i+1) sin theta) / H
    and beta_i = -theta: the GVFs are geometric sums (a flipped alpha or beta sign, a skipped
    or doubled (1 - gamma) scaling, an off-by-one in the cumulant time all fail here)."""
    y0, theta, v = -0.15, math.asin(0.06), 0.3
    truth = run_straight(y0, theta, v)
    K = truth.horizon
    assert K == 135
    a, b = y0 / H, v * T * math.sin(theta) / H
    want = closed_form(a, b, -theta, GAMMAS, K)
    np.testing.assert_allclose(truth.mean[0], want, atol=1e-9)
    np.testing.assert_allclose(truth.mean[1], want, atol=1e-9)
    assert np.all(truth.se == 0.0)  # deterministic: identical rollouts
    # the same without the (1 - gamma) scaling
    raw = run_straight(y0, theta, v, scale=False)
    np.testing.assert_allclose(raw.mean[0], closed_form(a, b, -theta, GAMMAS, K, scale=False),
                               atol=1e-7)
    # gamma = 0 is the next step's cumulant alone
    np.testing.assert_allclose(truth.mean[0, [0, 4]], [a + b, -theta], atol=1e-12)


def test_truncated_sum_is_within_its_bound_of_the_infinite_gvf():
    """Constant cumulants (heading along the road): v = c exactly for an infinite horizon;
    the K-step estimate is short of it by c gamma^K <= the reported tail bound."""
    truth = run_straight(0.1, 0.0, 0.3, horizon=20)
    infinite = np.array([0.1 / H] * 4 + [0.0] * 4)
    err = np.abs(truth.mean[0] - infinite)
    assert np.all(err <= truth.tail + 1e-12)
    np.testing.assert_allclose(err[:4], 0.1 / H * np.array(GAMMAS) ** 20, atol=1e-12)


def test_termination_stops_the_sum_after_the_terminal_cumulant():
    """Crossing the lane edge at +-H terminates (unclipped |alpha| > 1): with
    terminate_off_lane the terminal step's (clipped) cumulant counts, nothing after it;
    without it the clipped alpha = 1 keeps coming."""
    y0, theta, v = 0.30, math.asin(0.5), 0.3
    a, b = y0 / H, v * T * math.sin(theta) / H
    stop = next(i for i in range(200) if a + b * (i + 1) > 1.0)  # first step off the lane
    assert 0 < stop < 10
    truth = run_straight(y0, theta, v, terminate=True)
    K = truth.horizon
    want = closed_form(a, b, -theta, GAMMAS, K, stop=stop - 1)
    g = np.array(GAMMAS)
    want[:4] += (1 - g) * g ** stop * 1.0  # the terminal step's alpha, clipped to 1
    want[4:] += (1 - g) * g ** stop * -theta
    np.testing.assert_allclose(truth.mean[0], want, atol=1e-9)
    going = run_straight(y0, theta, v, terminate=False)
    assert np.all(going.mean[0, 1:4] > truth.mean[0, 1:4] + 1e-3)


def test_vectorised_rollout_is_the_serial_simulator():
    """One rollout of tau = keep the last action from a copy of the simulator's state equals
    stepping the CameraSim itself with the same noise stream (dynamics, labels, tracker)."""
    from gvfrl.bags.labels import beta_ahead
    from gvfrl.envs.camera_sim import ImageEffects
    from gvfrl.envs.jackal import JackalLaneEnv
    env = JackalLaneEnv(road="kidney", effects=ImageEffects.none())
    env.reset(seed=1)
    for _ in range(15):
        env.step([0.25, 0.4])
    sim = env.sim
    st = SimState.of(sim, env.last_action)
    gammas, K = [0.0, 0.5, 0.9], 40
    sim.rng = np.random.default_rng(7)
    want = np.zeros((3, 3))
    w = 1.0 - np.array(gammas)
    for _ in range(K):
        lab = sim.step(env.last_action)
        ahead = beta_ahead(sim.road, lab.s, sim.pose[2], 0.5)  # the label at the new pose and yaw
        want += np.array([lab.alpha, lab.beta, ahead])[:, None] * w
        w = w * np.array(gammas)
    got = monte_carlo_gvf_in_sim(sim, [st], action_low=env.action_low, action_high=env.action_high,
                                 gammas=gammas, tau=[0.0, 0.0], n_rollouts=1,
                                 rng=np.random.default_rng(7), horizon=K,
                                 cumulants=("alpha", "beta", "beta_ahead"), beta_ahead_m=0.5)
    np.testing.assert_allclose(got.mean[0], want.reshape(-1), atol=1e-6)
    assert abs(want[0, 0]) > 0.05 and abs(want[1, 0]) > 0.05  # a turning, non-trivial case
    assert abs(want[2, 0] - want[1, 0]) > 0.02  # the road turns within 0.5 m: beta_ahead is not beta


def test_window_search_is_the_roads_own():
    """The rollouts' label tracker picks the waypoint Road.nearest_index picks (same window,
    ties included), on a crossing road and when the window covers the whole road."""
    from gvfrl.evaluation.gvf_truth import _WindowSearch
    from gvfrl.sim.worlds import load_world
    rng = np.random.default_rng(0)
    for road, window in ((load_world("jackal", "figure8").road, 50), (straight_road(), 50),
                         (Road(resample_closed(np.array([[0, 0], [1, 0], [1, 1.0]]), 0.05), H), 40)):
        prev = rng.integers(0, len(road.points), 3000)
        xy = road.points[prev] + rng.normal(0.0, 0.3, (3000, 2))
        want = road.nearest_index(xy, prev, window)
        assert np.array_equal(_WindowSearch(road, window)(xy[:, 0], xy[:, 1], prev), want)


def test_tau_rollouts_spread_with_tau_std_and_clip_actions():
    """tau = LastActionGaussian(std): the rollouts differ (standard error > 0, shrinking as
    1 / sqrt(rollouts)), and two independent estimates agree within their errors."""
    road = straight_road()
    st = straight_state(road, 0.0, 0.0, 0.6)
    kw = dict(gammas=[0.9], action_low=LOW, action_high=HIGH, actuation_noise=False)
    few = monte_carlo_gvf(road, [st], tau=LastActionGaussian((0.1, 0.1)), n_rollouts=50,
                          rng=np.random.default_rng(1), **kw)
    many = monte_carlo_gvf(road, [st], tau=LastActionGaussian((0.1, 0.1)), n_rollouts=800,
                           rng=np.random.default_rng(2), **kw)
    assert np.all(few.se > 0)
    np.testing.assert_allclose(many.se / few.se, 0.25, rtol=0.35)  # 1 / sqrt(16)
    assert np.all(np.abs(few.mean - many.mean) < 4 * np.hypot(few.se, many.se))
    # symmetric steering noise from the centre, heading along the road: no mean drift
    assert np.all(np.abs(many.mean) < 4 * many.se + 1e-9)


def _tiny_predictor(path: Path, kind: str = "predictor") -> None:
    from gvfrl.modules.networks import make_gvf_predictor
    torch.manual_seed(0)
    net = make_gvf_predictor(60, 120, 8, light=True)
    spec = {"n_phi": 8, "light": True, "gammas": GAMMAS, "image_hw": [60, 120]}
    if kind == "predictor":
        torch.save({"state_dict": net.state_dict(), **spec}, path)
    else:  # the layout of gvfrl.agents.offline.save_policy
        torch.save({"kind": "gvf_bcq", "spec": spec, "predictor": net.state_dict()}, path)


def test_load_predictor_reads_both_files_and_names_bad_fields(tmp_path):
    from gvfrl.evaluation.predictions import load_predictor
    _tiny_predictor(tmp_path / "predictor.pt")
    _tiny_predictor(tmp_path / "policy.pt", kind="policy")
    a, b = load_predictor(tmp_path / "predictor.pt"), load_predictor(tmp_path / "policy.pt")
    assert a.names() == ["alpha@0", "alpha@0.5", "alpha@0.9", "alpha@0.95",
                         "beta@0", "beta@0.5", "beta@0.9", "beta@0.95"]
    for pa, pb in zip(a.module.parameters(), b.module.parameters()):
        assert torch.equal(pa, pb)
    torch.save({"state_dict": {}, "n_phi": 6, "gammas": GAMMAS}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="n_phi=6"):
        load_predictor(tmp_path / "bad.pt")
    torch.save({"state_dict": {}, "light": True}, tmp_path / "bad2.pt")
    with pytest.raises(ValueError, match=r"bad2.pt lacks the field\(s\) \['n_phi', 'gammas'\]"):
        load_predictor(tmp_path / "bad2.pt")
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_predictor(tmp_path / "nope.pt")


def _compose(overrides):
    from gvfrl.evaluation.prediction_config import register_prediction_configs
    register_prediction_configs()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="evaluate_predictions", overrides=list(overrides))


def test_app_end_to_end_tiny(tmp_path):
    """Two laps (a training road, a damaged test road), 4 rollouts per state: every output
    is written, and the metrics agree with the per-state CSV."""
    from gvfrl.evaluation.predictions import evaluate_predictions
    _tiny_predictor(tmp_path / "predictor.pt")
    cfg = _compose([f"predictor={tmp_path / 'predictor.pt'}", "states.roads=[kidney,oval-D]",
                    "states.directions=[ccw]", "states.duration_s=5", "states.warmup_s=1",
                    "n_rollouts=4", "truncation_tol=0.05", "progress=false", "device=auto"])
    out = tmp_path / "out"
    result = evaluate_predictions(cfg, out)  # device=auto (the pipeline's default) resolves
    for name in ("states.csv", "metrics.csv", "metrics.json", "scatter.png",
                 "lap_kidney_ccw.png", "lap_oval-D_ccw.png"):
        assert (out / name).stat().st_size > 0, name
    assert result["horizon_steps"] == horizon_for(GAMMAS, 0.05) == 59
    assert set(result["scopes"]) == {"all", "train", "test-D", "kidney_ccw", "oval-D_ccw",
                                     "kidney", "oval-D"}
    rows = list(csv.DictReader(open(out / "states.csv")))
    assert len(rows) == result["n_states"] == 2 * 5  # t = 1..5 s on each lap
    train = [r for r in rows if r["group"] == "train"]
    for name in result["predictions"]:
        err = np.mean([abs(float(r[f"pred_{name}"]) - float(r[f"true_{name}"])) for r in train])
        assert result["scopes"]["train"][name]["mae"] == pytest.approx(err, abs=1e-5)
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["scopes"]["test-D"]["beta@0.9"]["n"] == 5


def test_default_lap_plots_are_the_first_lap_of_each_group():
    from types import SimpleNamespace
    from gvfrl.evaluation.predictions import _laps_to_plot
    laps = [(SimpleNamespace(name=n), g) for n, g in (("circle_ccw", "train"), ("circle_cw", "train"),
                                                       ("oval_ccw", "test"), ("oval-D_cw", "test-D"))]
    assert [x[0].name for x in _laps_to_plot(laps, None)] == ["circle_ccw", "oval_ccw", "oval-D_cw"]
    assert [x[0].name for x in _laps_to_plot(laps, ["circle_cw"])] == ["circle_cw"]


def test_config_is_validated():
    with pytest.raises(Exception, match="n_rolouts"):
        _compose(["predictor=x.pt", "n_rolouts=3"])
    with pytest.raises(Exception, match="horizon"):
        _compose(["predictor=x.pt", "horizon=long"])
    cfg = OmegaConf.to_object(_compose(["predictor=x.pt"]))
    assert cfg.tau_std == [0.1, 0.1] and cfg.n_rollouts == 100 and len(cfg.states.roads) == 12


def test_unknown_road_or_lap_is_refused(tmp_path):
    from gvfrl.evaluation.predictions import evaluate_predictions
    _tiny_predictor(tmp_path / "predictor.pt")
    cfg = _compose([f"predictor={tmp_path / 'predictor.pt'}", "states.roads=[moon]"])
    with pytest.raises(ValueError, match="states.roads: unknown Jackal road"):
        evaluate_predictions(cfg, tmp_path / "out")
    cfg = _compose([f"predictor={tmp_path / 'predictor.pt'}", "plot_laps=[oval_up]"])
    with pytest.raises(ValueError, match=r"plot_laps: \['oval_up'\] not among the laps"):
        evaluate_predictions(cfg, tmp_path / "out")


def test_a_beta_ahead_predictor_is_checked_against_its_own_distance(tmp_path, monkeypatch):
    """A predictor of [alpha, beta_ahead] is checked in closed loop at the distance it was
    trained with (its predictor.pt's beta_ahead_m): its names and truths are beta_ahead's
    (bounded by pi/2); without a recorded distance it is refused, naming the file, before any
    lap is driven."""
    from gvfrl.evaluation.predictions import evaluate_predictions
    _tiny_predictor(tmp_path / "predictor.pt")
    st = torch.load(tmp_path / "predictor.pt", weights_only=False)
    torch.save({**st, "cumulants": ["alpha", "beta_ahead"]}, tmp_path / "nodist.pt")
    cfg = _compose([f"predictor={tmp_path / 'nodist.pt'}", "progress=false"])
    with pytest.raises(ValueError, match=r"nodist.pt predicts .*beta_ahead needs its distance"):
        evaluate_predictions(cfg, tmp_path / "out")
    assert not (tmp_path / "out" / "metrics.json").exists()
    torch.save({**st, "cumulants": ["alpha", "beta_ahead"], "beta_ahead_m": 0.5}, tmp_path / "ahead.pt")
    cfg = _compose([f"predictor={tmp_path / 'ahead.pt'}", "states.roads=[kidney]",
                    "states.directions=[cw]", "states.duration_s=3", "states.warmup_s=1",
                    "n_rollouts=2", "truncation_tol=0.05", "progress=false", "plots=false"])
    import gvfrl.evaluation.predictions as preds
    seen = []
    real = preds.monte_carlo_gvf_in_sim

    def spy(*a, **kw):
        seen.append((tuple(kw["cumulants"]), kw["beta_ahead_m"]))
        return real(*a, **kw)

    monkeypatch.setattr(preds, "monte_carlo_gvf_in_sim", spy)
    result = evaluate_predictions(cfg, tmp_path / "out")
    assert seen == [(("alpha", "beta_ahead"), 0.5)]  # the truth of what it predicts, at its distance
    assert result["cumulants"] == ["alpha", "beta_ahead"] and result["beta_ahead_m"] == 0.5
    assert result["predictions"][4:] == ["beta_ahead@0", "beta_ahead@0.5", "beta_ahead@0.9", "beta_ahead@0.95"]
    assert result["truncation_bound"]["beta_ahead@0.9"] == pytest.approx(math.pi / 2 * 0.9 ** 59)
    assert result["scopes"]["train"]["beta_ahead@0"]["true_std"] > 0.05  # kidney turns 0.5 m ahead


def test_beta_ahead_truth_sees_the_corner_before_the_vehicle():
    """Straight edge of a rectangle, tau = keep the last action, no noise: the projection's arc
    length is x_i = 1 + v T (i + 1) cos(theta) (m), so the road angle d m ahead is -theta until
    x_i + d passes the corner at x = 10 m and pi/2 - theta after it, while beta stays -theta.
    The GVFs are the discounted sums of that step function (a sign flip, a distance of 0 or
    the heading taken at x_i - d all fail)."""
    y0, theta, v, d = 0.0, math.asin(0.02), 0.3, 6.585
    road = straight_road()
    st = straight_state(road, y0, theta, v)
    truth = monte_carlo_gvf(road, [st], gammas=GAMMAS, tau=[0.0, 0.0], n_rollouts=2,
                            action_low=LOW, action_high=HIGH, rng=np.random.default_rng(0),
                            actuation_noise=False, cumulants=("beta", "beta_ahead"), beta_ahead_m=d)
    K = truth.horizon
    x = 1.0 + v * T * np.arange(1, K + 1) * math.cos(theta)
    assert np.abs(x + d - 10.0).min() > 0.01  # no step near the corner's interpolation
    ahead = np.where(x + d > 10.0, math.pi / 2, 0.0) - theta
    assert 0 < (x + d > 10.0).sum() < K
    g = np.array(GAMMAS)
    w = (1 - g)[None, :] * g[None, :] ** np.arange(K)[:, None]  # (K, n_g)
    want = np.concatenate([(-theta * w).sum(0), (ahead[:, None] * w).sum(0)])
    np.testing.assert_allclose(truth.mean[0], want, atol=1e-6)
    np.testing.assert_allclose(truth.tail, truncation_bound(GAMMAS, K, bounds=(math.pi / 2,) * 2))
    for bad in (None, 0.0, math.inf):
        with pytest.raises(ValueError, match="beta_ahead needs its distance"):
            monte_carlo_gvf(road, [st], gammas=GAMMAS, tau=[0.0, 0.0], n_rollouts=2, action_low=LOW,
                            action_high=HIGH, rng=np.random.default_rng(0), cumulants=("beta_ahead",),
                            beta_ahead_m=bad)
    with pytest.raises(ValueError, match="knows"):
        monte_carlo_gvf(road, [st], gammas=GAMMAS, tau=[0.0, 0.0], n_rollouts=2, action_low=LOW,
                        action_high=HIGH, rng=np.random.default_rng(0), cumulants=("gamma",))
