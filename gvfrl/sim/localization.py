"""LIDAR scan-matching localization as a localization-based controller receives it (AMCL-like).

The appendix: the MPC struggled with "noisy localization with LIDAR scan matching"; "Due to
computation constraints on the robot, the localization messages were output at less than
10Hz"; LIDAR localization "was not highly accurate but was sufficient; our tests showed that
it was repeatable to within roughly 5 centimeters". A ROS controller also receives each pose
some time after the scan it was computed from (scan matching, transport: the latency, typically
0.1-0.3 s). :class:`ScanMatchLocalization` models all three:

* scans at irregular intervals drawn uniformly from ``interval_s`` (all > 0.1 s: below 10 Hz);
* each scan's estimate = the true pose at the scan time (linear interpolation between control
  steps) + the *map error* at that place (:class:`MapError`, a smooth field fixed by the map:
  the same place always gives the same error, "repeatable") + a per-scan error (any callable
  pose -> pose, e.g. :class:`gvfrl.evaluation.policies.LocalizationNoise`: a drifting bias and
  jitter, the part that is not repeatable);
* each estimate is delivered ``latency`` s after its scan (uniform in ``latency_s``); the
  controller holds the newest delivered estimate until the next one arrives.

Lengths m, angles rad, times s.
"""

from __future__ import annotations

import math
import zlib
from collections import deque

import numpy as np

__all__ = ["MapError", "ScanMatchLocalization"]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class MapError:
    """A repeatable error field over the floor: (dx m, dy m, dyaw rad) at each place.

    Each component is a stationary Gaussian random field with std ``std_xy`` (position) or
    ``std_yaw`` and a Gaussian correlation of length ``length_m``, built from ``n_waves``
    random plane waves (random Fourier features: ``sigma sqrt(2/N) sum cos(k_i . p + phi_i)``
    with ``k_i ~ N(0, I / length^2)``). Fixed by ``seed`` (the map's name: see
    :meth:`for_map`).
    """

    def __init__(self, std_xy: float = 0.03, std_yaw: float = 0.02, length_m: float = 0.6,
                 seed: int = 0, n_waves: int = 128):
        if std_xy < 0 or std_yaw < 0:
            raise ValueError(f"MapError: stds must be >= 0, got {std_xy}, {std_yaw}")
        if length_m <= 0 or n_waves < 1:
            raise ValueError(f"MapError: need length_m > 0 and n_waves >= 1, got {length_m}, "
                             f"{n_waves}")
        rng = np.random.default_rng(seed)
        self.k = rng.standard_normal((3, n_waves, 2)) / length_m  # rad per m
        self.phase = rng.uniform(0, 2 * math.pi, (3, n_waves))
        self.amp = np.array([std_xy, std_xy, std_yaw])[:, None] * math.sqrt(2.0 / n_waves)
        self.std = (float(std_xy), float(std_yaw))

    @classmethod
    def for_map(cls, name: str, std_xy: float = 0.03, std_yaw: float = 0.02,
                length_m: float = 0.6) -> "MapError":
        """The error field of the map called ``name`` (the same road: the same field)."""
        return cls(std_xy, std_yaw, length_m, seed=zlib.crc32(f"map/{name}".encode()))

    def __call__(self, x: float, y: float) -> np.ndarray:
        """(dx, dy, dyaw) at the floor point (x, y)."""
        arg = self.k[..., 0] * x + self.k[..., 1] * y + self.phase
        return np.sum(self.amp * np.cos(arg), axis=1)


class ScanMatchLocalization:
    """The pose a controller receives each control step (see the module docstring).

    Args:
        dt: control period (s); one call = one step.
        interval_s: (min, max) of the uniform time between scans (s); None = a scan at every
            control step (synchronous, the idealised sensor).
        latency_s: (min, max) of the uniform delay between a scan and its delivery (s).
        map_error: :class:`MapError` (None = no repeatable error).
        scan_error: callable mapping a pose to its per-scan estimate, with ``reset()``
            (None = exact scans).
        seed: seed of the timing's random stream.
    """

    def __init__(self, dt: float = 0.1, interval_s=(0.12, 0.3), latency_s=(0.1, 0.3),
                 map_error: MapError | None = None, scan_error=None, seed: int = 0):
        if dt <= 0:
            raise ValueError(f"ScanMatchLocalization: dt must be > 0 s, got {dt}")
        for name, rng_ in (("interval_s", interval_s), ("latency_s", latency_s)):
            if rng_ is None and name == "interval_s":
                continue
            lo, hi = (float(v) for v in rng_)
            if not 0 <= lo <= hi or (name == "interval_s" and lo <= 0):
                raise ValueError(f"ScanMatchLocalization: {name} must be (min, max) with "
                                 f"0 {'<' if name == 'interval_s' else '<='} min <= max, "
                                 f"got {rng_}")
        self.dt = float(dt)
        self.interval = None if interval_s is None else tuple(float(v) for v in interval_s)
        self.latency = tuple(float(v) for v in latency_s)
        self.map_error, self.scan_error = map_error, scan_error
        self.seed = int(seed)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Start over (same seed: the same timing and errors)."""
        if seed is not None:
            self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        if self.scan_error is not None and callable(getattr(self.scan_error, "reset", None)):
            self.scan_error.reset()
        self.t = -self.dt  # time of the previous call
        self.prev = None  # (t, pose) of the previous call
        self.next_scan = 0.0
        self.queue: deque = deque()  # (delivery time, scan time, estimate)
        self.current = None
        self.current_scan_time = None
        self.scan_times: list[float] = []

    def _draw(self, lohi) -> float:
        lo, hi = lohi
        return lo if hi == lo else float(self.rng.uniform(lo, hi))

    def _estimate(self, pose: np.ndarray) -> np.ndarray:
        est = pose.copy()
        if self.map_error is not None:
            est += self.map_error(pose[0], pose[1])
        if self.scan_error is not None:
            est = np.asarray(self.scan_error(est), np.float64)
        est[2] = _wrap(est[2])
        return est

    def __call__(self, pose) -> np.ndarray:
        """The pose (x, y, yaw) the controller holds now, for the true ``pose`` now."""
        pose = np.asarray(pose, np.float64).reshape(3)
        t = self.t + self.dt
        if self.prev is None:  # the first call: localization initialised at the true pose
            self.current, self.current_scan_time = pose.copy(), t
        if self.interval is None:  # a scan at every step
            self._scan(t, pose)
        else:
            while self.next_scan <= t + 1e-12:
                ts = self.next_scan
                if self.prev is None or ts >= t - 1e-12:
                    p = pose
                else:  # between the two control steps: linear interpolation
                    t0, p0 = self.prev
                    a = (ts - t0) / (t - t0)
                    p = p0 + a * (pose - p0)
                    p[2] = p0[2] + a * _wrap(pose[2] - p0[2])
                self._scan(ts, p)
                self.next_scan = ts + self._draw(self.interval)
        while self.queue and self.queue[0][0] <= t + 1e-12:
            _, ts, est = self.queue.popleft()
            self.current, self.current_scan_time = est, ts
        self.t, self.prev = t, (t, pose)
        return self.current.copy()

    def _scan(self, ts: float, p: np.ndarray) -> None:
        self.scan_times.append(ts)
        arrival = ts + self._draw(self.latency)
        est = self._estimate(np.array(p, np.float64))
        # deliveries keep their order (a newer scan never overtakes an older one)
        if self.queue and arrival < self.queue[-1][0]:
            arrival = self.queue[-1][0]
        self.queue.append((arrival, ts, est))

    @property
    def age(self) -> float:
        """How old (s) the held pose's scan is now."""
        return self.t - self.current_scan_time
