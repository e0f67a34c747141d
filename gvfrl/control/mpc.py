"""Localization-based MPC baseline of the paper (appendix, "MPC Baseline") for the Jackal.

The controller receives a pose (x, y, yaw) in the world frame (m, rad; the caller supplies the
true pose plus AMCL-like noise, see :func:`noisy_pose`) and returns the Jackal action
``[steer (rad), target_speed (m/s)]``.

Model: unicycle, ``x' = x + v cos(yaw) dt``, ``y' = y + v sin(yaw) dt``, ``yaw' = yaw + omega dt``,
dt = 0.1 s, horizon 5 steps (the paper's window). Controls ``(v, omega)``; the optimized first
yaw rate is mapped back to steering with the Jackal's ``omega = yaw_rate_per_steer * steer``
(2.0 rad/s per rad, the constant of ``gvfrl.sim.vehicles.JackalParams``), clipped to
``[-pi/2, pi/2]``.

Reference: the centre waypoints (closed loop, driving order) are thinned so consecutive points
are at least ``min_spacing`` (2.5 cm) apart, then every ``downsample``-th (16) point is kept, as
in the paper. Choices where the paper is silent (constructor arguments, see docs/bcq.md): the
kept waypoints are joined by a periodic cubic spline (a polyline's corners would make the
reference yaw rate jump), the horizon's references are the spline points at arc lengths
``s0 + preview + (k + 1) v_ref dt`` ahead of the projection ``s0`` of the current position, with
the spline tangent as reference yaw; the cost is a weighted sum of squared position error,
heading error, speed error, yaw rate and control changes; solved by casadi's Opti with IPOPT
(exact nonlinear model, warm-started from the previous solution shifted by one step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import CubicSpline

__all__ = ["MPCWeights", "MPCController", "ReferencePath", "thin_waypoints", "noisy_pose"]


def thin_waypoints(waypoints: np.ndarray, min_spacing: float = 0.025, downsample: int = 16) -> np.ndarray:
    """Drop waypoints closer than ``min_spacing`` (m) to the last kept one, then keep every ``downsample``-th."""
    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 2:
        raise ValueError(f"mpc: waypoints must be an (N, 2) array with N >= 2, got shape {wp.shape}")
    if not np.isfinite(wp).all():
        raise ValueError("mpc: waypoints contain non-finite values")
    if min_spacing < 0 or int(downsample) < 1:
        raise ValueError(f"mpc: need min_spacing >= 0 and downsample >= 1, got {min_spacing}, {downsample}")
    kept = [wp[0]]
    for p in wp[1:]:
        if np.hypot(*(p - kept[-1])) >= min_spacing:
            kept.append(p)
    return np.asarray(kept)[:: int(downsample)]


class ReferencePath:
    """Arc-length parameterized spline through waypoints, densely sampled for projection.

    Args:
        points: (M, 2) waypoints in driving order (m).
        closed: closed loop (periodic spline) or open path.
        resolution: spacing of the dense samples used for the projection (m).
    """

    def __init__(self, points: np.ndarray, closed: bool = True, resolution: float = 0.005) -> None:
        pts = np.asarray(points, dtype=float)
        if closed and np.hypot(*(pts[0] - pts[-1])) < 1e-9:
            pts = pts[:-1]
        if pts.shape[0] < (3 if closed else 2):
            raise ValueError(f"mpc: need at least {3 if closed else 2} distinct waypoints after thinning, got {pts.shape[0]}")
        if closed:
            pts = np.vstack([pts, pts[:1]])
        seg = np.hypot(*np.diff(pts, axis=0).T)
        if (seg < 1e-9).any():
            raise ValueError("mpc: repeated consecutive waypoints after thinning")
        s = np.concatenate([[0.0], np.cumsum(seg)])
        self.closed, self.length = closed, float(s[-1])
        self._line = pts
        if closed:
            self._spline = CubicSpline(s, pts, bc_type="periodic")
        elif pts.shape[0] >= 3:
            self._spline = CubicSpline(s, pts, bc_type="natural")
        else:  # two points: a straight segment
            self._spline = None
        n = max(int(math.ceil(self.length / resolution)), 8)
        self.s = np.linspace(0.0, self.length, n, endpoint=not closed)
        self.xy = self.position(self.s)

    def _wrap(self, s: np.ndarray) -> np.ndarray:
        return np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)

    def position(self, s) -> np.ndarray:
        """(…, 2) positions at arc lengths ``s`` (m)."""
        s = self._wrap(np.asarray(s, dtype=float))
        if self._spline is None:
            t = (s / self.length)[..., None]
            return self._line[0] * (1 - t) + self._line[1] * t
        return self._spline(s)

    def heading(self, s) -> np.ndarray:
        """Tangent direction (rad) at arc lengths ``s``."""
        s = self._wrap(np.asarray(s, dtype=float))
        if self._spline is None:
            d = self._line[1] - self._line[0]
            return np.full(np.shape(s), math.atan2(d[1], d[0]))
        d = self._spline(s, 1)
        return np.arctan2(d[..., 1], d[..., 0])

    def project(self, xy: np.ndarray, around: float | None = None, window: float = 1.0) -> float:
        """Arc length of the dense sample nearest to ``xy``; within ``+-window`` m of ``around`` if given."""
        if around is None:
            idx = np.arange(self.s.size)
        else:
            step = self.s[1] - self.s[0]
            k0 = int(round(self._wrap(np.asarray(around)) / step))
            half = int(window / step)
            idx = np.arange(k0 - half, k0 + half + 1)
            idx = np.mod(idx, self.s.size) if self.closed else np.clip(idx, 0, self.s.size - 1)
        d2 = np.sum((self.xy[idx] - xy) ** 2, axis=1)
        return float(self.s[idx[int(np.argmin(d2))]])


@dataclass(frozen=True)
class MPCWeights:
    """Cost weights (tuned for 0.4 m/s on Jackal-sized roads; a choice)."""

    position: float = 10.0  # per m^2
    heading: float = 0.1  # per rad^2 (0 oscillates; 1 leaves ~1 cm outward offset on R = 1.5 m)
    speed: float = 1.0  # per (m/s)^2
    yaw_rate: float = 0.0  # per (rad/s)^2 (any value biases curves outward)
    d_yaw_rate: float = 0.1  # per (rad/s)^2, change between steps (also from the last command)
    d_speed: float = 1.0  # per (m/s)^2


def noisy_pose(pose, rng: np.random.Generator, std_xy: float = 0.02, std_yaw: float = 0.02) -> np.ndarray:
    """AMCL-like localization: the true pose (x, y, yaw) plus Gaussian noise (m, m, rad)."""
    x, y, yaw = (float(v) for v in pose)
    return np.array([x + rng.normal(0, std_xy), y + rng.normal(0, std_xy), yaw + rng.normal(0, std_yaw)])


class MPCController:
    """Unicycle MPC tracking the centre waypoints; returns ``[steer rad, target_speed m/s]``.

    Args:
        waypoints: (N, 2) centre waypoints (m) in driving order.
        closed: the waypoints form a closed loop (the paper's roads); False for an open path.
        target_speed: reference speed (m/s; the paper tuned its MPC for 0.4).
        horizon: optimization window in steps (paper: 5).
        dt: step (s; the 10 Hz control period).
        min_spacing: waypoint thinning distance (m; paper: 0.025).
        downsample: keep every n-th thinned waypoint (paper: 16).
        preview: extra arc length (m) between the projection and the first reference point.
        yaw_rate_per_steer: Jackal steering gain, omega = k * steer (rad/s per rad).
        steer_limit: |steer| bound (rad).
        speed_bounds: (min, max) target speed (m/s; the Jackal action box 0.1 .. 0.6).
        max_yaw_rate: |omega| bound (rad/s); default ``yaw_rate_per_steer * steer_limit``.
        weights: :class:`MPCWeights`.
        max_iter: IPOPT iteration cap.
    """

    def __init__(
        self,
        waypoints: np.ndarray,
        *,
        closed: bool = True,
        target_speed: float = 0.4,
        horizon: int = 5,
        dt: float = 0.1,
        min_spacing: float = 0.025,
        downsample: int = 16,
        preview: float = 0.0,
        yaw_rate_per_steer: float = 2.0,
        steer_limit: float = math.pi / 2,
        speed_bounds: tuple[float, float] = (0.1, 0.6),
        max_yaw_rate: float | None = None,
        weights: MPCWeights = MPCWeights(),
        max_iter: int = 100,
    ) -> None:
        if horizon < 1 or dt <= 0:
            raise ValueError(f"MPCController: need horizon >= 1 and dt > 0, got {horizon}, {dt}")
        if yaw_rate_per_steer <= 0 or steer_limit <= 0:
            raise ValueError(
                f"MPCController: yaw_rate_per_steer and steer_limit must be > 0, got {yaw_rate_per_steer}, {steer_limit}"
            )
        lo, hi = float(speed_bounds[0]), float(speed_bounds[1])
        if not 0 <= lo <= target_speed <= hi:
            raise ValueError(f"MPCController: need speed_bounds[0] <= target_speed <= speed_bounds[1], got {speed_bounds}, {target_speed}")
        self.path = ReferencePath(thin_waypoints(waypoints, min_spacing, downsample), closed=closed)
        self.horizon, self.dt, self.target_speed, self.preview = int(horizon), float(dt), float(target_speed), float(preview)
        self.yaw_rate_per_steer, self.steer_limit = float(yaw_rate_per_steer), float(steer_limit)
        self.speed_bounds = (lo, hi)
        self.max_yaw_rate = float(max_yaw_rate) if max_yaw_rate is not None else self.yaw_rate_per_steer * self.steer_limit
        self.weights = weights
        self._solver = self._build(max_iter)
        self.reset()

    # ------------------------------------------------------------------ NLP
    def _build(self, max_iter: int) -> ca.Function:
        h, dt, w = self.horizon, self.dt, self.weights
        opti = ca.Opti()
        X = opti.variable(3, h + 1)  # x, y, yaw
        U = opti.variable(2, h)  # v, omega
        x0 = opti.parameter(3)
        ref = opti.parameter(3, h)  # reference x, y, yaw for steps 1..h
        u_prev = opti.parameter(2)
        opti.subject_to(X[:, 0] == x0)
        cost = 0
        for k in range(h):
            v, om = U[0, k], U[1, k]
            yaw = X[2, k]
            opti.subject_to(X[0, k + 1] == X[0, k] + v * ca.cos(yaw) * dt)
            opti.subject_to(X[1, k + 1] == X[1, k] + v * ca.sin(yaw) * dt)
            opti.subject_to(X[2, k + 1] == yaw + om * dt)
            cost += w.position * ((X[0, k + 1] - ref[0, k]) ** 2 + (X[1, k + 1] - ref[1, k]) ** 2)
            cost += w.heading * (X[2, k + 1] - ref[2, k]) ** 2
            cost += w.speed * (v - self.target_speed) ** 2 + w.yaw_rate * om**2
            prev = u_prev if k == 0 else U[:, k - 1]
            cost += w.d_speed * (v - prev[0]) ** 2 + w.d_yaw_rate * (om - prev[1]) ** 2
        opti.subject_to(opti.bounded(self.speed_bounds[0], U[0, :], self.speed_bounds[1]))
        opti.subject_to(opti.bounded(-self.max_yaw_rate, U[1, :], self.max_yaw_rate))
        opti.minimize(cost)
        opti.solver(
            "ipopt",
            {"print_time": False, "error_on_fail": False},
            {"print_level": 0, "sb": "yes", "max_iter": int(max_iter), "tol": 1e-6,
             "warm_start_init_point": "yes", "mu_init": 1e-3},
        )
        # variables given as inputs act as the initial guess (the warm start)
        return opti.to_function("jackal_mpc", [x0, ref, u_prev, X, U], [X, U])

    # ------------------------------------------------------------------ control
    def reset(self, command: tuple[float, float] | None = None) -> None:
        """Forget the progress along the path and the warm start.

        Args:
            command: the previous control ``(v m/s, omega rad/s)`` that the first solve's
                control-change penalty refers to; default ``(target_speed, 0)``.
        """
        self._s = None
        self._X = None
        self._U = None
        self._u_prev = np.array(command if command is not None else (self.target_speed, 0.0), dtype=float)
        self.last_info: dict = {}

    def reference(self, pose) -> np.ndarray:
        """The horizon's reference (3, horizon): x, y (m), yaw (rad, unwrapped near the pose's yaw)."""
        x, y, yaw = (float(v) for v in pose)
        self._s = self.path.project(np.array([x, y]), around=self._s)
        s = self._s + self.preview + self.target_speed * self.dt * np.arange(1, self.horizon + 1)
        xy = self.path.position(s)
        ryaw = np.unwrap(np.concatenate([[yaw], self.path.heading(s)]))[1:]
        return np.vstack([xy.T, ryaw])

    def solve(self, pose) -> tuple[float, float]:
        """Optimize from ``pose``; returns the first control ``(v m/s, omega rad/s)``; details in ``last_info``."""
        pose = np.asarray(pose, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"MPCController: pose must be finite (x, y, yaw), got {pose}")
        ref = self.reference(pose)
        if self._X is None:
            X0 = np.column_stack([pose, ref])
            X0[2] = np.concatenate([[pose[2]], ref[2]])
            U0 = np.tile(self._u_prev[:, None], (1, self.horizon))
        else:  # shift the previous solution by one step
            X0 = np.column_stack([pose, self._X[:, 2:], self._X[:, -1:]])
            X0[2] = pose[2] + np.unwrap(X0[2] - pose[2])
            U0 = np.column_stack([self._U[:, 1:], self._U[:, -1:]])
        X, U = self._solver(pose, ref, self._u_prev, X0, U0)
        X, U = np.asarray(X), np.asarray(U)
        stats = self._solver.stats()
        ok = bool(stats.get("success", False)) and np.isfinite(U).all()
        if not ok:  # keep the previous command rather than an unconverged iterate
            U = np.tile(self._u_prev[:, None], (1, self.horizon))
            X = X0
        self._X, self._U = X, U
        v, om = float(U[0, 0]), float(U[1, 0])
        self._u_prev = np.array([v, om])
        self.last_info = {"success": ok, "status": stats.get("return_status"), "reference": ref, "states": X, "controls": U}
        return v, om

    def __call__(self, pose) -> np.ndarray:
        """The Jackal action ``[steer (rad), target_speed (m/s)]`` for ``pose``."""
        v, om = self.solve(pose)
        steer = float(np.clip(om / self.yaw_rate_per_steer, -self.steer_limit, self.steer_limit))
        return np.array([steer, v], dtype=np.float32)
