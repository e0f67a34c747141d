"""Waypoint controllers: pure pursuit and the paper's random-walk exploration controller.

Both output the Jackal action ``[steer (rad), target speed (m/s)]`` where steer is the bearing
to a target point minus the yaw, clipped to [-pi/2, pi/2] (the appendix's eq. 9). For the car
(TORCS-like) use :class:`CarPurePursuit`, which outputs ``[steer, speed_cmd]`` in [-1, 1], or
:class:`CarRandomWalk`, the same pursuit of a wandering lateral offset with noisy steering and
speed (the driver of the TORCS-like readability rollouts).
"""

from __future__ import annotations

import math

import numpy as np

from .road import resample_closed, window_nearest, wrap_pad

__all__ = ["PurePursuit", "RandomWalkController", "CarPurePursuit", "CarRandomWalk"]

HALF_PI = math.pi / 2


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class _Tracker:
    """Tracks the nearest waypoint index along a closed path with a local search."""

    def __init__(self, waypoints, window: int = 40):
        self.wp = np.ascontiguousarray(waypoints, dtype=np.float64)
        self.n = len(self.wp)
        self.window = window
        self._padded = wrap_pad(self.wp, window)
        self.idx = None

    def nearest(self, x: float, y: float) -> int:
        if self.idx is None:
            d = self.wp - (x, y)
            self.idx = int(np.einsum("ij,ij->i", d, d).argmin())
        else:
            self.idx = window_nearest(self.wp, self._padded, self.window, self.idx, x, y)
        return self.idx


class PurePursuit:
    """Steer towards the waypoint ``lookahead`` m ahead of the nearest one, at ``speed`` m/s.

    Args:
        waypoints: (N, 2) closed path in driving order (m).
        lookahead: m; speed: m/s.
    """

    def __init__(self, waypoints, lookahead: float = 0.35, speed: float = 0.4):
        self.path = resample_closed(np.asarray(waypoints, np.float64), 0.01)
        self.tracker = _Tracker(self.path, window=60)
        self.ahead = max(int(round(lookahead / 0.01)), 1)
        self.speed = speed

    def reset(self) -> None:
        self.tracker.idx = None

    def act(self, x: float, y: float, yaw: float) -> np.ndarray:
        i = self.tracker.nearest(x, y)
        tx, ty = self.path[(i + self.ahead) % len(self.path)]
        steer = _wrap(math.atan2(ty - y, tx - x) - yaw)
        return np.array([max(-HALF_PI, min(HALF_PI, steer)), self.speed], np.float32)


class RandomWalkController:
    """The appendix's random-walk exploration controller (eqs. 9-12).

    Target poses j = 1, 2, ... follow the centre waypoints (index j mod N) plus a position noise
    that random-walks, ``eps_j = clip(eps_{j-1} + N(0, pos_step^2 I), -pos_clip, pos_clip)``,
    and a target speed that random-walks, ``v_j = v_{j-1} + N(0, speed_step^2)`` from
    ``v_1 = 0.35``. The target index advances once the robot is within ``reach`` (2.5 cm) of
    the current target (eq. 10). Action: steer = clip(bearing to target - yaw, +-pi/2),
    speed = clip(v_j, 0.2, 0.5) (eq. 9).

    The appendix's eq. 12 writes N(0, 0.02): we read 0.02 as the standard deviation (m, m/s):
    a choice. The speed random walk itself is kept inside [speed_min, speed_max] (reflected at
    the bounds) so that it cannot drift away for ever: a choice; eq. 11 leaves it unbounded.
    ``target_spacing`` (m) thins the waypoints the targets step through: the paper's
    waypoints were recorded by localization at a few cm spacing.

    A target the robot passes without reaching would make it circle back (or turn on the
    spot): a target within ``skip_distance`` (m) whose bearing is ``skip_angle`` (rad) or more
    off the heading is skipped (a choice; the appendix is silent). ``skip_angle = pi/2``
    skips only targets behind.
    """

    #: the constructor's settings a config section may carry (``from_settings``)
    SETTINGS = ("target_spacing", "pos_step", "pos_clip", "speed_step", "reach", "skip_angle", "skip_distance")

    def __init__(self, waypoints, rng: np.random.Generator, target_spacing: float = 0.08,
                 pos_step: float = 0.02, pos_clip: float = 0.3, speed_step: float = 0.02,
                 speed_init: float = 0.35, speed_min: float = 0.2, speed_max: float = 0.5,
                 reach: float = 0.025, start_index: int | None = None,
                 skip_angle: float = HALF_PI, skip_distance: float = 0.3):
        if not 0.0 < skip_angle <= math.pi:
            raise ValueError(f"RandomWalkController: skip_angle must lie in (0, pi] rad, got {skip_angle}")
        if skip_distance < 0:
            raise ValueError(f"RandomWalkController: skip_distance must be >= 0 m, got {skip_distance}")
        self.skip_angle, self.skip_distance = float(skip_angle), float(skip_distance)
        self.wp = resample_closed(np.asarray(waypoints, np.float64), target_spacing)
        self.rng = rng
        self.pos_step, self.pos_clip = pos_step, pos_clip
        self.speed_step, self.speed_min, self.speed_max = speed_step, speed_min, speed_max
        self.speed_init, self.reach = speed_init, reach
        self.start_index = start_index
        self.reset()

    @classmethod
    def from_settings(cls, waypoints, rng: np.random.Generator, settings, **kw) -> "RandomWalkController":
        """A controller with the :data:`SETTINGS` read from ``settings`` (a config section such
        as :class:`gvfrl.bags.config.ControllerConfig`)."""
        return cls(waypoints, rng, **{k: getattr(settings, k) for k in cls.SETTINGS}, **kw)

    def reset(self, x: float | None = None, y: float | None = None) -> None:
        """Start a new target sequence at the waypoint nearest (x, y) (or ``start_index``)."""
        if x is not None:
            j = int(((self.wp - (x, y)) ** 2).sum(1).argmin()) + 1
        else:
            j = self.start_index or 0
        self.j = j
        self.eps = np.zeros(2)
        self.v = self.speed_init
        self.target = self.wp[self.j % len(self.wp)] + self.eps

    def _advance(self) -> None:
        self.j += 1
        self.eps = np.clip(self.eps + self.rng.normal(0.0, self.pos_step, 2),
                           -self.pos_clip, self.pos_clip)
        v = self.v + self.rng.normal(0.0, self.speed_step)
        if v > self.speed_max:
            v = 2 * self.speed_max - v
        if v < self.speed_min:
            v = 2 * self.speed_min - v
        self.v = v
        self.target = self.wp[self.j % len(self.wp)] + self.eps

    def act(self, x: float, y: float, yaw: float) -> np.ndarray:
        tx, ty = self.target
        if math.hypot(tx - x, ty - y) < self.reach:
            self._advance()
            tx, ty = self.target
        # a target passed without reaching it would make the robot circle back: skip targets
        # that are near and far off the heading (class docstring; a choice)
        for _ in range(len(self.wp)):
            bearing = math.atan2(ty - y, tx - x)
            if abs(_wrap(bearing - yaw)) < self.skip_angle or math.hypot(tx - x, ty - y) > self.skip_distance:
                break
            self._advance()
            tx, ty = self.target
        steer = _wrap(math.atan2(ty - y, tx - x) - yaw)
        v = max(self.speed_min, min(self.speed_max, self.v))
        return np.array([max(-HALF_PI, min(HALF_PI, steer)), v], np.float32)


class CarPurePursuit:
    """Pure pursuit for the kinematic bicycle: delta = atan(2 L sin(err) / lookahead).

    Args: waypoints (N, 2) m in driving order; lookahead (m); steer_lock (rad);
    wheelbase (m); speed_cmd in [-1, 1].
    """

    def __init__(self, waypoints, lookahead: float = 15.0, steer_lock: float = 0.366,
                 wheelbase: float = 2.6, speed_cmd: float = 0.0):
        self.path = resample_closed(np.asarray(waypoints, np.float64), 0.5)
        self.tracker = _Tracker(self.path, window=40)
        self.ahead = max(int(round(lookahead / 0.5)), 1)
        self.lookahead = lookahead
        self.steer_lock, self.wheelbase, self.speed_cmd = steer_lock, wheelbase, speed_cmd

    def reset(self) -> None:
        self.tracker.idx = None

    def pursue(self, x: float, y: float, yaw: float, tx: float, ty: float) -> float:
        """The pure-pursuit steering towards (tx, ty) in steer units (delta / steer_lock), unclipped."""
        err = _wrap(math.atan2(ty - y, tx - x) - yaw)
        return math.atan(2 * self.wheelbase * math.sin(err) / self.lookahead) / self.steer_lock

    def act(self, x: float, y: float, yaw: float) -> np.ndarray:
        i = self.tracker.nearest(x, y)
        tx, ty = self.path[(i + self.ahead) % len(self.path)]
        return np.array([max(-1.0, min(1.0, self.pursue(x, y, yaw, tx, ty))), self.speed_cmd], np.float32)


class CarRandomWalk(CarPurePursuit):
    """A noisy driver for the car: pure pursuit of a point ``lookahead`` m ahead, shifted sideways
    by a wandering offset, with Ornstein-Uhlenbeck steering noise and a piecewise-constant
    speed command. It covers the lane (alpha) and headings across it (beta) while mostly
    staying on the road, so that rollouts of it show the GVF targets over their range.

    Args:
        waypoints: (N, 2) centreline (m) in driving order.
        half_width: half of the lane width H (m); the offset is in units of H (alpha's).
        rng: numpy Generator (all randomness).
        lookahead: m. offset_std: stationary std of the offset (units of H), clipped to
            +-``offset_max``. offset_tau: its correlation time (s). steer_noise: stationary std
            of the steering noise (steer units, [-1, 1]), correlation time ``steer_tau`` (s).
        speed_cmd_range: the speed command is drawn uniformly in this range ([-1, 1] maps to
            [0.5, 1] x max speed) and held for an exponential time of mean ``speed_hold`` s.
        dt: control period (s; 0.1 = 10 Hz).
    """

    def __init__(self, waypoints, half_width: float, rng: np.random.Generator, *, lookahead: float = 15.0,
                 offset_std: float = 0.4, offset_max: float = 0.8, offset_tau: float = 3.0,
                 steer_noise: float = 0.1, steer_tau: float = 0.5, speed_cmd_range=(-1.0, 0.6),
                 speed_hold: float = 5.0, dt: float = 0.1, steer_lock: float = 0.366, wheelbase: float = 2.6):
        super().__init__(waypoints, lookahead=lookahead, steer_lock=steer_lock, wheelbase=wheelbase)
        if half_width <= 0 or offset_tau <= 0 or steer_tau <= 0 or speed_hold <= 0 or dt <= 0:
            raise ValueError("CarRandomWalk: half_width, offset_tau, steer_tau, speed_hold and dt must be > 0")
        lo, hi = (float(v) for v in speed_cmd_range)
        if not -1.0 <= lo <= hi <= 1.0:
            raise ValueError(f"CarRandomWalk: speed_cmd_range {list(speed_cmd_range)} must lie within [-1, 1], low <= high")
        self.rng = rng
        self.half_width = float(half_width)
        self.offset_std, self.offset_max = float(offset_std), float(offset_max)
        self.steer_noise = float(steer_noise)
        self.speed_lo, self.speed_hi = lo, hi
        self.dt = float(dt)
        self._k_offset = math.exp(-self.dt / float(offset_tau))   # AR(1) form of the OU step
        self._k_steer = math.exp(-self.dt / float(steer_tau))
        self._p_redraw = 1.0 - math.exp(-self.dt / float(speed_hold))
        tangent = np.roll(self.path, -1, axis=0) - np.roll(self.path, 1, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        self.left = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # unit normal to the left
        self.reset()

    def reset(self) -> None:
        """A new episode: offset and noise drawn from their stationary laws, a new speed."""
        super().reset()
        self.offset = float(np.clip(self.rng.normal(0.0, self.offset_std), -self.offset_max, self.offset_max))
        self.noise = float(self.rng.normal(0.0, self.steer_noise))
        self.speed_cmd = float(self.rng.uniform(self.speed_lo, self.speed_hi))

    def act(self, x: float, y: float, yaw: float) -> np.ndarray:
        """``[steer, speed_cmd]`` in [-1, 1] towards the shifted look-ahead point."""
        k, j = self._k_offset, self._k_steer
        self.offset = float(np.clip(k * self.offset + math.sqrt(1 - k * k) * self.offset_std * self.rng.normal(),
                                    -self.offset_max, self.offset_max))
        self.noise = j * self.noise + math.sqrt(1 - j * j) * self.steer_noise * self.rng.normal()
        if self.rng.random() < self._p_redraw:
            self.speed_cmd = float(self.rng.uniform(self.speed_lo, self.speed_hi))
        i = (self.tracker.nearest(x, y) + self.ahead) % len(self.path)
        tx, ty = self.path[i] + self.offset * self.half_width * self.left[i]
        steer = self.pursue(x, y, yaw, tx, ty) + self.noise
        return np.array([max(-1.0, min(1.0, steer)), self.speed_cmd], np.float32)
