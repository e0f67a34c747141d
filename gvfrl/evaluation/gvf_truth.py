"""The true GVFs of a Jackal simulator state, by Monte Carlo rollouts of the target policy tau.

Definition (the conventions of :class:`gvfrl.objectives.GVFLoss` and docs/gvf.md): for the
cumulants ``c = [alpha, beta]`` (docs/conventions.md; or any of ``CUMULANT_BOUNDS``'s names, such as
``beta_ahead``, the road angle ``beta_ahead_m`` metres ahead, :func:`gvfrl.bags.labels.beta_ahead`)
and each discount gamma_j,

    v_kj(s) = E_tau[ sum_{i>=0} gamma_j^i * sc_j * c_k(t+i+1) * prod_{m=1..i} (1 - terminated(t+m)) ]

with ``sc_j = 1 - gamma_j`` (``scale_cumulant``, the default) or 1. This is the fixed point of
the TD target ``y = sc c' + gamma (1 - terminated') v(s')``: the cumulant of the step that
terminates is counted, nothing after it. The offline GVF learner never sees a termination
(the processed dataset's transitions all have ``terminated = False``), so
``terminate_off_lane=False`` (the default) matches it; ``True`` ends the sum when the vehicle
leaves the lane (the env's ``terminated``, unclipped |alpha| > 1).

A rollout starts from a :class:`SimState` (pose, speed, yaw-rate state, the label tracker's
waypoint, last action) and applies tau, :class:`gvfrl.gvf.policies.LastActionGaussian`:
``a_t ~ N(last_action, diag(std^2))``, clipped to the action box as the env clips every
command, and the clipped action becomes the next last action (as ``JackalLaneEnv.step``).
A tau that sets only some action dimensions (``dims``) keeps the others' last action exactly
(:meth:`LastActionGaussian.truth_std`).
Many rollouts run at once, vectorised over numpy arrays: :func:`jackal_step` is
:meth:`gvfrl.sim.vehicles.Jackal.step` over arrays (the same arithmetic, tested against it),
and the labels come from the label tracker's window search (the candidates of
:meth:`gvfrl.sim.road.Road.nearest_index`, read as contiguous windows) and
:meth:`gvfrl.sim.road.Road.query`'s projection.
No image is rendered: the cumulants depend only on the pose.

Randomness: each rollout has its own actuation noise and action draws from ``rng``; the
simulator's own generator at the state is not reused (all rollouts from one generator state
would be the same path, and the GVF is an expectation over the noise).

Truncation: the sum stops after ``horizon`` steps K; with |c_k| <= c_max (1 for alpha, pi/2 rad
for beta and beta_ahead) the neglected tail of the scaled sum is at most ``gamma^K c_max`` (unscaled:
``gamma^K c_max / (1 - gamma)``). :func:`horizon_for` picks the smallest K with
``gamma^K <= tol`` for the largest gamma (tol 1e-3: K = 135 steps = 13.5 s for gamma 0.95).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..gvf.policies import LastActionGaussian
from ..sim.road import Road, wrap_pad
from ..sim.vehicles import JackalParams

__all__ = ["SimState", "GVFTruth", "jackal_step", "horizon_for", "truncation_bound",
           "CUMULANT_BOUNDS", "cumulant_bounds", "monte_carlo_gvf", "monte_carlo_gvf_in_sim"]

#: max |c_k| of the cumulants [alpha, beta]: alpha is clipped to [-1, 1], beta to [-pi/2, pi/2] rad.
CUMULANT_BOUNDS = (1.0, math.pi / 2)
#: the cumulants a rollout can sum, with their max |c_k| (beta_ahead is clipped as beta is)
_BOUND_OF = {"alpha": 1.0, "beta": math.pi / 2, "beta_ahead": math.pi / 2}


def cumulant_bounds(cumulants: Sequence[str], beta_ahead_m: float | None = None) -> tuple:
    """max |c_k| of each of ``cumulants`` (names of :data:`_BOUND_OF`); refuses an unknown name
    and a ``beta_ahead`` without its distance ``beta_ahead_m`` (m)."""
    bad = [c for c in cumulants if c not in _BOUND_OF]
    if bad or not cumulants:
        raise ValueError(f"cumulants: {list(cumulants)}: the Monte Carlo truth knows {sorted(_BOUND_OF)}")
    if "beta_ahead" in cumulants and (beta_ahead_m is None or not (math.isfinite(beta_ahead_m) and beta_ahead_m > 0)):
        raise ValueError(f"cumulants: beta_ahead needs its distance beta_ahead_m, a finite distance > 0 m "
                         f"(0 would be beta), got {beta_ahead_m}")
    return tuple(_BOUND_OF[c] for c in cumulants)


@dataclass(frozen=True)
class SimState:
    """What the future cumulants of a Jackal :class:`~gvfrl.envs.camera_sim.CameraSim` depend on.

    x, y (m), yaw (rad), v (m/s), omega (rad/s, the yaw-rate actuator's state), index (the
    label tracker's nearest waypoint), last_action ([steer rad, target speed m/s]).
    """

    x: float
    y: float
    yaw: float
    v: float
    omega: float
    index: int
    last_action: tuple[float, float]

    @classmethod
    def of(cls, sim, last_action) -> "SimState":
        """Snapshot of ``sim`` (a CameraSim with a Jackal) and the env's ``last_action``."""
        veh = sim.vehicle
        la = np.asarray(last_action, np.float64).reshape(2)
        return cls(float(veh.x), float(veh.y), float(veh.yaw), float(veh.v), float(veh.omega),
                   int(sim.index), (float(la[0]), float(la[1])))


@dataclass
class GVFTruth:
    """Monte Carlo GVFs of S states.

    mean, se: (S, n_cumulants * n_gammas), cumulant-major like ``phi``
    (``[c0@g0..gK, c1@g0..gK, ...]`` for the cumulants in order, by default alpha and beta): the average over the rollouts and its standard error
    (std with ddof=1 / sqrt(n_rollouts); NaN for one rollout). horizon: steps summed; tail: (n_phi,) bound on the
    truncated part of each sum; n_rollouts: rollouts per state.
    """

    mean: np.ndarray
    se: np.ndarray
    horizon: int
    tail: np.ndarray
    n_rollouts: int


def horizon_for(gammas: Sequence[float], tol: float = 1e-3) -> int:
    """Smallest K >= 1 with ``gamma^K <= tol`` for every gamma (steps)."""
    if not 0.0 < tol < 1.0:
        raise ValueError(f"truncation tolerance must lie in (0, 1), got {tol}")
    k = 1
    for g in gammas:
        if not 0.0 <= g < 1.0:
            raise ValueError(f"every gamma must lie in [0, 1), got {list(gammas)}")
        if g > 0.0:
            k = max(k, math.ceil(math.log(tol) / math.log(g) - 1e-12))
    return k


def truncation_bound(gammas: Sequence[float], horizon: int, scale_cumulant: bool = True,
                     bounds: Sequence[float] = CUMULANT_BOUNDS) -> np.ndarray:
    """(n_c * n_g,) bound on |v - (sum of the first ``horizon`` terms)|, cumulant-major."""
    g = np.asarray(gammas, np.float64)
    tail = g ** horizon if scale_cumulant else g ** horizon / (1.0 - g)
    return (np.asarray(bounds, np.float64)[:, None] * tail[None, :]).reshape(-1)


def jackal_step(x, y, yaw, v, omega, steer, target_speed, params: JackalParams, yaw_slip: float,
                noise: np.ndarray | None, yaw_slip_per_speed: float = 0.0, max_slip: float = 0.9):
    """:meth:`gvfrl.sim.vehicles.Jackal.step` over arrays of vehicles (one control period).

    Args: state arrays (N,) x, y (m), yaw (rad), v (m/s), omega (rad/s); actions steer (rad)
    and target_speed (m/s), (N,); noise: (N, 2) standard normal draws scaled here by
    ``speed_noise`` and ``yaw_noise`` (the scalar model's two ``rng.normal`` draws), or None;
    yaw_slip, yaw_slip_per_speed, max_slip: the floor's slip, growing with the speed per
    physics substep as in the scalar model (``Jackal.slip``).
    Returns the new (x, y, yaw, v, omega).
    """
    p = params
    w_nom = np.clip(p.yaw_rate_per_steer * steer, -p.max_yaw_rate, p.max_yaw_rate)
    v_cmd = np.clip(target_speed, 0.0, p.max_speed) * np.maximum(np.cos(steer), 0.0)
    if noise is None:
        nv = nw = 0.0
    else:
        nv, nw = p.speed_noise * noise[:, 0], p.yaw_noise * noise[:, 1]
    dt = 1.0 / p.physics_hz
    kv = dt / (p.speed_tau + dt)
    kw = dt / (p.yaw_tau + dt)
    for _ in range(int(round(p.physics_hz / p.control_hz))):
        v = v + kv * (v_cmd - v)
        if yaw_slip_per_speed:
            w_cmd = w_nom * (1.0 - np.minimum(max_slip, yaw_slip + yaw_slip_per_speed * v))
        else:
            w_cmd = w_nom * (1.0 - yaw_slip)
        omega = omega + kw * (w_cmd - omega)
        va, wa = np.maximum(v + nv, 0.0), omega + nw
        x = x + va * np.cos(yaw) * dt
        y = y + va * np.sin(yaw) * dt
        yaw = yaw + wa * dt
    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    return x, y, yaw, v, omega


class _WindowSearch:
    """:meth:`Road.nearest_index` with ``prev_index`` and ``window`` (the simulator's label
    tracker), over many positions: the same candidates in the same order (so the same argmin,
    ties included), read as contiguous windows of the wrap-padded x and y coordinates instead
    of a fancy-indexed (N, 2w+1, 2) gather (7x faster for 6,000 rollouts)."""

    def __init__(self, road: Road, window: int):
        self.road, self.window, self.n = road, int(window), len(road.points)
        self.exhaustive = 2 * self.window + 1 >= self.n
        if not self.exhaustive:
            view = np.lib.stride_tricks.sliding_window_view
            self.wx = view(wrap_pad(road.points[:, 0], self.window), 2 * self.window + 1)
            self.wy = view(wrap_pad(road.points[:, 1], self.window), 2 * self.window + 1)

    def __call__(self, x: np.ndarray, y: np.ndarray, prev: np.ndarray) -> np.ndarray:
        if self.exhaustive:
            return self.road.nearest_index(np.stack([x, y], 1), prev, self.window)
        dx = self.wx[prev] - x[:, None]
        dy = self.wy[prev] - y[:, None]
        dx *= dx
        dy *= dy
        dx += dy
        return (prev - self.window + dx.argmin(1)) % self.n


def _tau_std(tau) -> np.ndarray:
    if isinstance(tau, LastActionGaussian):
        return np.asarray(tau.truth_std(), np.float64)  # 0 on the dimensions tau leaves to the behavior
    std = np.asarray(tau, np.float64).reshape(-1)
    if std.shape != (2,) or (std < 0).any() or not np.isfinite(std).all():
        raise ValueError(f"tau: a LastActionGaussian or 2 standard deviations >= 0 (rad, m/s), "
                         f"got {tau!r}")
    return std


def _cumulants(road, q, yaw, cumulants, beta_ahead_m) -> np.ndarray:
    """(N, n_c) cumulants at the projected poses ``q`` (a RoadQuery) with headings ``yaw`` (rad)."""
    def ahead():  # imported here: gvfrl.bags pulls in the Hydra config schemas (about 1 s)
        from ..bags.labels import beta_ahead
        return beta_ahead(road, q.s, yaw, beta_ahead_m)

    cols = {"alpha": lambda: q.alpha, "beta": lambda: q.beta, "beta_ahead": ahead}
    return np.stack([np.asarray(cols[c](), np.float64) for c in cumulants], 1)


def _rollout_chunk(road, params, slip, window, starts, gammas, std, n_rollouts, low, high,
                   rng, horizon, scale, terminate, actuation_noise, cumulants=("alpha", "beta"),
                   beta_ahead_m=None):
    """Sums of one group of states: returns (S, R, n_c, n_g)."""
    rep = n_rollouts
    kin = np.array([[s.x, s.y, s.yaw, s.v, s.omega] for s in starts], np.float64)
    x, y, yaw, v, w = np.repeat(kin, rep, axis=0).T.copy()
    index = np.repeat(np.array([s.index for s in starts], np.int64), rep)
    last = np.repeat(np.array([s.last_action for s in starts], np.float64), rep, axis=0)
    n = len(x)
    g = np.asarray(gammas, np.float64)
    weight = (1.0 - g) if scale else np.ones_like(g)  # sc_j gamma_j^i, i = 0
    alive = np.ones(n)
    acc = np.zeros((n, len(cumulants), len(g)))
    draw_actions = bool((std > 0).any())
    search = _WindowSearch(road, window)
    for _ in range(horizon):
        noise = rng.standard_normal((n, 2)) if actuation_noise else None
        a = last + std * rng.standard_normal((n, 2)) if draw_actions else last
        # the env's command: clipped to the action box, in float32 (JackalLaneEnv.step)
        a = np.clip(a, low, high).astype(np.float32).astype(np.float64)
        x, y, yaw, v, w = jackal_step(x, y, yaw, v, w, a[:, 0], a[:, 1], params, slip[0], noise,
                                      yaw_slip_per_speed=slip[1], max_slip=slip[2])
        last = a
        index = search(x, y, index)
        q = road.query(np.stack([x, y], 1), yaw, prev_index=index, window=0)  # projection
        c = _cumulants(road, q, yaw, cumulants, beta_ahead_m)  # c(t+i+1)
        acc += (alive[:, None] * c)[:, :, None] * weight[None, None, :]
        if terminate:
            alive = alive * (np.abs(q.track_pos) <= 1.0)
        weight = weight * g
    return acc.reshape(len(starts), rep, len(cumulants), len(g))


def monte_carlo_gvf(road: Road, starts: Sequence[SimState], *, gammas: Sequence[float], tau,
                    n_rollouts: int, action_low: Sequence[float], action_high: Sequence[float],
                    rng: np.random.Generator, params: JackalParams = JackalParams(),
                    yaw_slip: float = 0.1, yaw_slip_per_speed: float = 0.0, max_slip: float = 0.9,
                    window: int = 50, horizon: int | None = None,
                    tol: float = 1e-3, scale_cumulant: bool = True,
                    terminate_off_lane: bool = False, actuation_noise: bool = True,
                    max_batch: int = 20_000, cumulants: Sequence[str] = ("alpha", "beta"),
                    beta_ahead_m: float | None = None) -> GVFTruth:
    """Monte Carlo GVFs of ``starts`` on ``road`` (in its driving direction).

    Args:
        road: the road as the simulator drives it (``CameraSim.road``).
        starts: the states; gammas: discounts in [0, 1).
        tau: a :class:`LastActionGaussian`, or its two standard deviations (rad, m/s; 0 allowed
            here: "keep the last action exactly").
        n_rollouts: rollouts per state (one gives no standard error: NaN).
        action_low, action_high: the env's action box ([steer rad, target speed m/s]).
        rng: source of every rollout's actuation noise and actions.
        params, yaw_slip, yaw_slip_per_speed, max_slip: the vehicle (``sim.vehicle.p`` and
            its slip model, ``Jackal.slip``).
        window: label tracker's half window in waypoints (``sim.window``).
        horizon: steps summed (None: :func:`horizon_for` (gammas, tol)).
        scale_cumulant, terminate_off_lane, actuation_noise: see the module docstring.
        max_batch: rollouts simulated at once (memory).
        cumulants: the cumulants summed, in this order (``alpha``, ``beta``, ``beta_ahead``);
        beta_ahead_m: the distance (m) of ``beta_ahead``, which it requires.
    """
    if n_rollouts < 1:
        raise ValueError(f"n_rollouts must be >= 1, got {n_rollouts}")
    if len(starts) == 0:
        raise ValueError("monte_carlo_gvf: no start state")
    bounds = cumulant_bounds(cumulants, beta_ahead_m)
    std = _tau_std(tau)
    k = horizon_for(gammas, tol) if horizon is None else int(horizon)
    if k < 1:
        raise ValueError(f"horizon must be >= 1 step, got {horizon}")
    low, high = np.asarray(action_low, np.float64), np.asarray(action_high, np.float64)
    per = max(1, max_batch // n_rollouts)
    sums = [
        _rollout_chunk(road, params, (yaw_slip, yaw_slip_per_speed, max_slip), window, starts[i:i + per], gammas, std,
                       n_rollouts, low, high, rng, k, scale_cumulant, terminate_off_lane,
                       actuation_noise, tuple(cumulants), beta_ahead_m)
        for i in range(0, len(starts), per)
    ]
    g = np.concatenate(sums, 0)  # (S, R, n_c, n_g)
    s = len(starts)
    mean = g.mean(1).reshape(s, -1)
    if n_rollouts > 1:
        se = (g.std(1, ddof=1) / math.sqrt(n_rollouts)).reshape(s, -1)
    else:
        se = np.full_like(mean, np.nan)
    return GVFTruth(mean=mean, se=se, horizon=k, n_rollouts=int(n_rollouts),
                    tail=truncation_bound(gammas, k, scale_cumulant, bounds))


def monte_carlo_gvf_in_sim(sim, starts: Sequence[SimState], *, action_low, action_high,
                           **kwargs) -> GVFTruth:
    """:func:`monte_carlo_gvf` with the road, vehicle and window of a ``CameraSim``; the
    actuation noise follows ``sim.actuation_noise`` unless given."""
    kwargs.setdefault("actuation_noise", sim.actuation_noise)
    return monte_carlo_gvf(sim.road, starts, action_low=action_low, action_high=action_high,
                           params=sim.vehicle.p, yaw_slip=sim.vehicle.yaw_slip,
                           yaw_slip_per_speed=getattr(sim.vehicle, "yaw_slip_per_speed", 0.0),
                           max_slip=getattr(sim.vehicle, "max_slip", 0.9), window=sim.window, **kwargs)
