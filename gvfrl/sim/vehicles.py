"""Vehicle models: the Jackal (differential drive) and a car (kinematic bicycle).

Both integrate their physics at ``physics_hz`` (>= 50 Hz) inside one 10 Hz control step and
hold the state as plain floats (the hot path avoids numpy for scalars).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["JackalParams", "Jackal", "CarParams", "Car", "car_target_speed"]


@dataclass(frozen=True)
class JackalParams:
    """Differential-drive Jackal.

    Steering -> yaw rate: the steering action is a heading correction (rad), as in the
    random-walk controller's eq. 9 (steer = bearing to the target - yaw). The base turns at
    ``omega_cmd = yaw_rate_per_steer * steer`` (rad/s), saturated at ``max_yaw_rate``; on a
    floor with yaw slip ``sigma`` the achieved yaw rate is ``(1 - sigma) * omega`` (skid
    steering on high-friction carpet loses part of the commanded turn), with
    ``sigma = yaw_slip + yaw_slip_per_speed * |v|`` growing with the speed v (m/s), capped
    at ``max_slip``.
    Speed: the base drives at ``target_speed * cos(steer)`` (a differential drive slows down to
    turn sharply and turns on the spot at steer = +-pi/2, which lets the random-walk controller
    reach targets close to its side), first order with time constant ``speed_tau`` (s),
    saturated at ``max_speed`` (m/s). Actuation noise: Gaussian on the achieved speed and yaw
    rate.
    """

    yaw_rate_per_steer: float = 2.0  # rad/s per rad
    max_yaw_rate: float = 3.0  # rad/s
    speed_tau: float = 0.25  # s
    yaw_tau: float = 0.08  # s, yaw-rate response
    max_speed: float = 2.0  # m/s (the Jackal's own limit; the env clips lower)
    speed_noise: float = 0.01  # m/s std per control step
    yaw_noise: float = 0.03  # rad/s std per control step
    physics_hz: float = 50.0
    control_hz: float = 10.0


class Jackal:
    """State (x, y, yaw, v, omega) of a Jackal; ``step`` advances one control period.

    yaw_slip: fraction of the commanded yaw rate lost at standstill; yaw_slip_per_speed:
    the fraction lost more per m/s (see :class:`JackalParams`)."""

    max_slip = 0.9

    def __init__(self, params: JackalParams = JackalParams(), yaw_slip: float = 0.1,
                 yaw_slip_per_speed: float = 0.0):
        if params.physics_hz < 50:
            raise ValueError(f"physics_hz must be >= 50, got {params.physics_hz}")
        if not 0 <= yaw_slip < 1 or yaw_slip_per_speed < 0:
            raise ValueError(f"Jackal: need 0 <= yaw_slip < 1 and yaw_slip_per_speed >= 0, "
                             f"got {yaw_slip}, {yaw_slip_per_speed}")
        self.p = params
        self.yaw_slip = float(yaw_slip)
        self.yaw_slip_per_speed = float(yaw_slip_per_speed)
        self.n_sub = int(round(params.physics_hz / params.control_hz))
        self.dt = 1.0 / params.physics_hz
        self.reset(0.0, 0.0, 0.0)

    def reset(self, x: float, y: float, yaw: float, v: float = 0.0) -> None:
        self.x, self.y, self.yaw, self.v, self.omega = float(x), float(y), float(yaw), float(v), 0.0

    def slip(self, v: float) -> float:
        """The fraction of the commanded yaw rate lost at speed ``v`` (m/s)."""
        return min(self.max_slip, self.yaw_slip + self.yaw_slip_per_speed * abs(v))

    def step(self, steer: float, target_speed: float, rng: np.random.Generator | None) -> None:
        """Apply ``[steer (rad), target_speed (m/s)]`` for one control period."""
        p = self.p
        w_nom = max(-p.max_yaw_rate, min(p.max_yaw_rate, p.yaw_rate_per_steer * steer))
        ks, s0, smax = self.yaw_slip_per_speed, self.yaw_slip, self.max_slip
        v_cmd = max(0.0, min(p.max_speed, target_speed)) * max(math.cos(steer), 0.0)
        nv = nw = 0.0
        if rng is not None:
            nv, nw = rng.normal(0.0, p.speed_noise), rng.normal(0.0, p.yaw_noise)
        dt = self.dt
        kv = dt / (p.speed_tau + dt)
        kw = dt / (p.yaw_tau + dt)
        x, y, yaw, v, w = self.x, self.y, self.yaw, self.v, self.omega
        for _ in range(self.n_sub):
            v += kv * (v_cmd - v)
            w_cmd = w_nom * (1.0 - min(smax, s0 + ks * v)) if ks else w_nom * (1.0 - s0)
            w += kw * (w_cmd - w)
            va, wa = max(v + nv, 0.0), w + nw
            x += va * math.cos(yaw) * dt
            y += va * math.sin(yaw) * dt
            yaw += wa * dt
        self.x, self.y, self.yaw, self.v, self.omega = x, y, yaw, v, w
        self.yaw = (self.yaw + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class CarParams:
    """Kinematic bicycle with first-order speed response and grip-limited understeer.

    steer in [-1, 1] scales the front wheel angle up to ``steer_lock`` (rad, TORCS's default
    lock is 0.366 rad); yaw rate = v tan(delta) / wheelbase, reduced as lateral acceleration
    v * yaw_rate approaches ``grip * lat_accel_limit`` (m/s^2): yaw rate is divided by
    ``sqrt(1 + (a_lat / a_max)^2)`` (understeer on low-grip surfaces such as dirt).
    Speeds in km/h at the interface.
    """

    wheelbase: float = 2.6  # m
    steer_lock: float = 0.366  # rad
    steer_tau: float = 0.1  # s, steering actuator
    speed_tau: float = 2.0  # s
    lat_accel_limit: float = 9.0  # m/s^2 on dry asphalt
    max_speed_kmh: float = 100.0
    speed_noise_kmh: float = 0.2
    steer_noise: float = 0.005
    physics_hz: float = 50.0
    control_hz: float = 10.0


def car_target_speed(cmd: float, max_speed_kmh: float) -> float:
    """Speed action in [-1, 1] -> target speed in [0.5, 1.0] x max speed (km/h)."""
    cmd = max(-1.0, min(1.0, cmd))
    return (0.75 + 0.25 * cmd) * max_speed_kmh


class Car:
    """State (x, y, yaw, v m/s, delta) of a car; ``step`` advances one control period."""

    def __init__(self, params: CarParams = CarParams(), grip: float = 1.0):
        if params.physics_hz < 50:
            raise ValueError(f"physics_hz must be >= 50, got {params.physics_hz}")
        self.p = params
        self.grip = float(grip)
        self.n_sub = int(round(params.physics_hz / params.control_hz))
        self.dt = 1.0 / params.physics_hz
        self.reset(0.0, 0.0, 0.0)

    @property
    def speed_kmh(self) -> float:
        return self.v * 3.6

    def reset(self, x: float, y: float, yaw: float, v_kmh: float = 0.0) -> None:
        self.x, self.y, self.yaw = float(x), float(y), float(yaw)
        self.v, self.delta, self.omega = v_kmh / 3.6, 0.0, 0.0

    def step(self, steer: float, speed_cmd: float, rng: np.random.Generator | None) -> None:
        """Apply ``[steer in [-1, 1], speed_cmd in [-1, 1]]`` for one control period."""
        p = self.p
        d_cmd = max(-1.0, min(1.0, steer)) * p.steer_lock
        v_cmd = car_target_speed(speed_cmd, p.max_speed_kmh) / 3.6
        nv = nd = 0.0
        if rng is not None:
            nv, nd = rng.normal(0.0, p.speed_noise_kmh / 3.6), rng.normal(0.0, p.steer_noise)
        dt = self.dt
        kv = dt / (p.speed_tau + dt)
        kd = dt / (p.steer_tau + dt)
        a_max = p.lat_accel_limit * self.grip
        x, y, yaw, v, d = self.x, self.y, self.yaw, self.v, self.delta
        w = 0.0
        for _ in range(self.n_sub):
            v += kv * (v_cmd - v) + nv * kv
            v = max(v, 0.0)
            d += kd * (d_cmd + nd - d)
            w = v * math.tan(d) / p.wheelbase
            a_lat = v * w
            w /= math.sqrt(1.0 + (a_lat / a_max) ** 2)
            x += v * math.cos(yaw) * dt
            y += v * math.sin(yaw) * dt
            yaw += w * dt
        self.x, self.y, self.v, self.delta, self.omega = x, y, v, d, w
        self.yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
