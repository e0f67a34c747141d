"""The two gymnasium environments: checkers, formulas, determinism, symmetry, render paths."""

import math

import gymnasium as gym
import numpy as np
import pytest

import gvfrl.envs  # noqa: F401  (registers the ids)
from gvfrl.envs import ImageEffects, JackalLaneEnv, TorcsLikeEnv, priority_probabilities
from gvfrl.sim.camera import JACKAL_CROP, TORCS_CROP, preprocess
from gvfrl.sim.controllers import CarPurePursuit, PurePursuit, RandomWalkController
from gvfrl.sim.vehicles import Car, CarParams, Jackal, JackalParams, car_target_speed


def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env
    check_env(gym.make("gvfrl/JackalLane-v0", road="oval").unwrapped, skip_render_check=False)
    check_env(gym.make("gvfrl/JackalLane-v0").unwrapped)
    # defaults: the nine training tracks drawn by eq. 15 (the checker resets with one seed
    # several times and expects the same episode each time)
    check_env(gym.make("gvfrl/TorcsLike-v0").unwrapped)


def test_torchrl_check_env_specs():
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs
    for env in (JackalLaneEnv(road="circle"), TorcsLikeEnv(roads=["g-track-1"], low_dim=True)):
        check_env_specs(GymWrapper(env))


def test_observation_layout():
    env = JackalLaneEnv(road="circle", low_dim=True)
    obs, info = env.reset(seed=0)
    assert obs["pixels"].shape == (1, 60, 120) and obs["pixels"].dtype == np.uint8
    assert set(obs) == {"pixels", "speed", "last_action", "lowdim"}
    assert {"alpha", "beta", "pose", "road"} <= set(info)
    tenv = TorcsLikeEnv(roads=["g-track-1"])
    obs, info = tenv.reset(seed=0)
    assert obs["pixels"].shape == (1, 64, 128)
    assert {"trackPos", "angle", "speedX", "distFromStart", "distRaced"} <= set(info)


def _rollout(env, seed, n=40):
    obs, info = env.reset(seed=seed)
    ctrl = RandomWalkController(env.road.points, np.random.default_rng(seed))
    ctrl.reset(*info["pose"][:2])
    out = []
    for _ in range(n):
        a = ctrl.act(*info["pose"])
        obs, r, term, trunc, info = env.step(a)
        out.append((obs["pixels"].copy(), r, info["alpha"]))
    return out


def test_determinism_under_seed():
    a = _rollout(JackalLaneEnv(road="kidney"), 3)
    b = _rollout(JackalLaneEnv(road="kidney"), 3)
    c = _rollout(JackalLaneEnv(road="kidney"), 4)
    assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a, b))
    assert any(x[1] != y[1] for x, y in zip(a, c))


def test_jackal_reward_and_termination():
    env = JackalLaneEnv(road="circle", max_speed=0.5)
    obs, info = env.reset(seed=0)
    for k in range(400):
        obs, r, term, trunc, info = env.step([-0.5, 0.5])  # steer right on a CCW circle
        assert r == pytest.approx(info["speed"] * (math.cos(info["beta"]) - abs(info["alpha"])))
        if term:
            break
    assert term and abs(info["track_pos"]) > 1.0 and abs(info["alpha"]) == 1.0
    env = JackalLaneEnv(road="circle", time_limit=1.0)
    env.reset(seed=0)
    outs = [env.step([0.1, 0.3]) for _ in range(10)]
    assert [o[3] for o in outs] == [False] * 9 + [True]


def test_torcs_reward_sign_and_scale():
    env = TorcsLikeEnv(roads=["g-track-1"])
    obs, info = env.reset(seed=0)
    for _ in range(30):
        obs, r, term, trunc, info = env.step([0.2, 1.0])
    expected = 0.0002 * info["speedX"] * (math.cos(info["beta"]) - abs(info["alpha"]))
    assert r == pytest.approx(expected)
    assert info["speedX"] == pytest.approx(obs["speed"][0])


def test_priority_road_sampling_formula():
    assert np.allclose(priority_probabilities([0, 0, 0]), 1 / 3)
    n = np.array([100.0, 300.0, 1200.0])
    kappa = n.mean()
    expected = np.exp(-n / kappa) / np.exp(-n / kappa).sum()
    assert np.allclose(priority_probabilities(n), expected)
    env = TorcsLikeEnv(roads=["g-track-1", "g-track-2"], max_steps=5)
    env.reset(seed=0)
    first = env.roads[env._road_i]
    for _ in range(5):
        env.step([0.0, 0.0])
    env.reset()
    assert env.n_steps[env.roads.index(first)] == 5
    assert np.allclose(env.road_probabilities(), priority_probabilities(env.n_steps))


def _episodes(env, seed, lengths):
    """reset(seed=seed), then one episode per length (unseeded resets between them), each
    driven with a fixed action until its length or the end; (road, pixels, reward) rows."""
    rows = []
    obs, info = env.reset(seed=seed)
    for k, n in enumerate(lengths):
        if k:
            obs, info = env.reset()
        rows.append((info["road"], obs["pixels"].copy(), None))
        for _ in range(n):
            obs, r, term, trunc, info = env.step([0.05, 0.3])
            rows.append((info["road"], obs["pixels"].copy(), r))
            if term or trunc:
                break
    return rows


def _same_rows(a, b):
    return len(a) == len(b) and all(x[0] == y[0] and np.array_equal(x[1], y[1]) and x[2] == y[2]
                                    for x, y in zip(a, b))


def test_seeded_reset_reproduces_episodes_on_a_used_env():
    lengths = [6, 3, 8, 2]
    fresh = _episodes(TorcsLikeEnv(), 7, lengths)
    used = TorcsLikeEnv()
    _episodes(used, 1, [90, 1, 60, 2, 120, 40])  # a history: eq. 15 is far from uniform now
    assert used.n_steps.std() > 10 and not np.allclose(used.road_probabilities(), 1 / 9)
    assert _same_rows(_episodes(used, 7, lengths), fresh)
    assert len({r[0] for r in fresh}) > 1  # several tracks were drawn
    # the history restarts with the seed, and then grows again over unseeded resets
    used.reset(seed=3)
    assert np.array_equal(used.n_steps, np.zeros(9))
    road = used.roads[used._road_i]
    for _ in range(4):
        used.step([0.0, 0.0])
    used.reset()
    assert used.n_steps[used.roads.index(road)] == 4 and used.n_steps.sum() == 4


def test_cycle_sampling_restarts_with_the_seed():
    env = TorcsLikeEnv(roads=["dirt-2", "forza", "g-track-1"], road_sampling="cycle")
    seen = []
    for seed in (0, None, 5, None, None, None):
        _, info = env.reset(seed=seed)
        env.step([0.0, 0.0])
        seen.append(info["road"])
    assert seen == ["dirt-2", "forza", "dirt-2", "forza", "g-track-1", "dirt-2"]


def test_batched_env_keeps_the_history_across_its_resets():
    """TorchRL's path: BatchedGymEnv.set_seed seeds env i once with seed + i, then the
    rollout's partial resets are unseeded, so eq. 15's n_i accumulate (a curriculum)."""
    import torch
    from gvfrl.envs import BatchedGymEnv
    roads = ["dirt-2", "forza", "g-track-1"]
    envs = [TorcsLikeEnv(roads=roads, max_steps=m) for m in (3, 5)]
    benv = BatchedGymEnv(envs)
    benv.set_seed(11)
    g = torch.Generator().manual_seed(0)
    benv.rollout(31, lambda td: td.set("action", torch.rand(2, 2, generator=g) * 2 - 1),
                 break_when_any_done=False)
    for env, m in zip(envs, (3, 5)):
        # every finished episode truncated at m steps; its track keeps n_i = m
        assert env.n_steps.sum() > 0 and set(np.unique(env.n_steps)) <= {0.0, float(m)}
    # the same envs driven by hand: set_seed's reset(seed + i), then unseeded resets
    for i, m in enumerate((3, 5)):
        hand = TorcsLikeEnv(roads=roads, max_steps=m)
        hand.reset(seed=11 + i)
        for _ in range(31):
            hand.reset() if hand.t in (0, m) else None
            hand.step([0.0, 0.0])
        assert np.array_equal(hand.n_steps, envs[i].n_steps)


def test_eq15_track_draws_at_reset_follow_the_formula():
    """2,000 resets with fixed n_i (no steps between them, so nothing is recorded): the
    drawn tracks against eq. 15 by a chi-square test (fixed seed: deterministic)."""
    from scipy.stats import chi2
    roads = ["dirt-2", "forza", "g-track-1", "g-track-2"]
    n = np.array([0.0, 150.0, 400.0, 900.0])
    env = TorcsLikeEnv(roads=roads)
    env.reset(seed=2024)
    env.n_steps = n.copy()
    counts = np.zeros(len(roads))
    for _ in range(2000):
        _, info = env.reset()
        counts[roads.index(info["road"])] += 1
    assert np.array_equal(env.n_steps, n)
    p = np.exp(-n / n.mean()) / np.exp(-n / n.mean()).sum()  # eq. 15, kappa = mean n
    expected = 2000 * p
    stat = ((counts - expected) ** 2 / expected).sum()
    assert stat < chi2.ppf(0.999, df=len(roads) - 1), (counts, expected)


def test_mirror_symmetry_image_and_labels():
    """Mirrored world and pose give the mirrored image and -alpha, -beta. Bilinear lookup:
    with nearest, a sample within float32 rounding of a texel boundary (a tie) can pick the
    neighbouring texel on one side only, which at a tape edge is a large difference."""
    kw = dict(road="kidney", effects=ImageEffects.none(), actuation_noise=False,
              start_offset=0.1, start_heading=0.15, policy_sampling="linear")
    env, mir = JackalLaneEnv(**kw), JackalLaneEnv(mirror=True, **{**kw, "start_offset": -0.1,
                                                                     "start_heading": -0.15})
    o, i = env.reset(seed=0)
    om, im = mir.reset(seed=0)
    for k in range(30):
        assert im["alpha"] == pytest.approx(-i["alpha"], abs=1e-9)
        assert im["beta"] == pytest.approx(-i["beta"], abs=1e-9)
        diff = np.abs(om["pixels"][0].astype(int) - o["pixels"][0, :, ::-1]).max()
        assert diff <= 1
        a = np.array([0.3 * math.sin(k / 5), 0.4])
        o, _, _, _, i = env.step(a)
        om, _, _, _, im = mir.step(a * [-1, 1])


@pytest.mark.parametrize("road", ["rectangle_round-D", "complex-D", "figure8"])
def test_render_paths_agree_jackal(road):
    """Policy image rendered directly == the appendix's preprocessing of the full-HD frame."""
    env = JackalLaneEnv(road=road)
    obs, info = env.reset(seed=1)
    ctrl = PurePursuit(env.road.points, speed=0.4)
    for k in range(25):
        obs, *_, info = env.step(ctrl.act(*info["pose"]) + np.array([0.4, 0.0]) * (k % 2))
        if k % 8 == 0:
            frame = env.sim.render_sensor()
            assert frame.shape == (1080, 1920, 3)
            direct = env.sim.render_policy()
            mad = np.abs(preprocess(frame, JACKAL_CROP).astype(float) - direct).mean()
            assert mad <= 3.0, (road, k, mad)


def test_render_paths_agree_torcs():
    env = TorcsLikeEnv(roads=["wheel-2"])
    obs, info = env.reset(seed=2)
    for _ in range(20):
        env.step([0.05, 0.5])
    mad = np.abs(preprocess(env.sim.render_sensor(), TORCS_CROP).astype(float)
                 - env.sim.render_policy()).mean()
    assert mad <= 3.0


def test_jackal_steady_state_dynamics():
    p = JackalParams(speed_noise=0, yaw_noise=0)
    j = Jackal(p, yaw_slip=0.2)
    for _ in range(50):
        j.step(0.3, 0.4, None)
    assert j.v == pytest.approx(0.4 * math.cos(0.3), abs=1e-3)  # slows to turn
    assert j.omega == pytest.approx(2.0 * 0.3 * 0.8, abs=1e-3)  # k * steer * (1 - slip)


def test_car_kinematics_and_speed_map():
    assert car_target_speed(-1, 100) == 50 and car_target_speed(1, 100) == 100
    car = Car(CarParams(speed_noise_kmh=0, steer_noise=0, max_speed_kmh=40), grip=1.0)
    car.reset(0, 0, 0, v_kmh=20)
    for _ in range(200):
        car.step(0.1, -1.0, None)
    v = car.v
    delta = 0.1 * 0.366
    w_kin = v * math.tan(delta) / 2.6
    a = v * w_kin
    assert car.speed_kmh == pytest.approx(20.0, abs=0.1)
    assert car.omega == pytest.approx(w_kin / math.sqrt(1 + (a / 9.0) ** 2), rel=1e-3)


def test_random_walk_controller_bounds_and_progress():
    env = JackalLaneEnv(road="rectangle", effects=ImageEffects.none())
    obs, info = env.reset(seed=5)
    ctrl = RandomWalkController(env.road.points, np.random.default_rng(5))
    ctrl.reset(*info["pose"][:2])
    eps = []
    for _ in range(600):
        a = ctrl.act(*info["pose"])
        assert -math.pi / 2 <= a[0] <= math.pi / 2 and 0.2 <= a[1] <= 0.5
        eps.append(np.abs(ctrl.eps).max())
        obs, r, term, trunc, info = env.step(a)
        assert not term
    assert max(eps) <= 0.3 and max(eps) > 0.02  # the target noise random-walks, clipped
    assert ctrl.j > 80  # advanced along the road (8 cm targets): more than 6 m in 60 s


def test_pure_pursuit_laps_test_roads():
    for road in ("rectangle_round", "oval", "complex"):
        env = JackalLaneEnv(road=road, max_speed=0.4, time_limit=60)
        obs, info = env.reset(seed=0)
        ctrl = PurePursuit(env.road.points, speed=0.4)
        for _ in range(600):
            obs, r, term, trunc, info = env.step(ctrl.act(*info["pose"]))
            assert not term, road
    env = TorcsLikeEnv(roads=["alpine-2"], max_steps=300)
    obs, info = env.reset(seed=0)
    ctrl = CarPurePursuit(env.sim.road.points)
    for _ in range(300):
        obs, r, term, trunc, info = env.step(ctrl.act(*info["pose"]))
        assert not term


def test_random_walk_skips_a_near_target_far_off_the_heading():
    """A target 0.2 m away at 80 degrees off the heading: with skip_angle = pi/2 (only targets
    behind skipped) the controller turns towards it; with skip_angle = 1.0 rad it moves on to
    the next target, straight ahead on a straight road."""
    line = np.stack([np.linspace(0.0, 10.0, 101), np.zeros(101)], 1)
    for skip, expect_sharp in ((math.pi / 2, True), (1.0, False)):
        ctrl = RandomWalkController(line, np.random.default_rng(0), target_spacing=0.25, pos_step=0.0,
                                    skip_angle=skip)
        ctrl.reset(0.0, 0.0)
        ang = math.radians(80)
        ctrl.target = np.array([0.2 * math.cos(ang), 0.2 * math.sin(ang)])
        steer = float(ctrl.act(0.0, 0.0, 0.0)[0])
        if expect_sharp:
            assert steer == pytest.approx(ang, abs=1e-6)
        else:
            assert abs(steer) < 0.05  # the next target lies ahead on the x axis
    with pytest.raises(ValueError, match="skip_angle"):
        RandomWalkController(line, np.random.default_rng(0), skip_angle=0.0)
