"""``gvfrl/TorcsLike-v0``: a car on TORCS-like tracks, seen by a driver's-eye gray camera.

Observation: ``pixels`` uint8 (1, 64, 128) gray with the horizon cropped out (as the
appendix's modified TORCS), ``speed`` (1,) km/h, ``last_action`` (2,); with ``low_dim``
also ``lowdim`` = [alpha, beta]. Action: [steer, speed_cmd] in [-1, 1]^2; the speed command
maps linearly to a target speed in [0.5, 1.0] x ``max_speed_kmh``.

Reward: ``r = 0.0002 * v_kmh * (cos beta - |alpha|)``. The appendix prints ``+ |alpha|``: that
sign would reward leaving the centre and is taken to be a typo (docs/simulator.md).
Terminated when the car leaves the road (|trackPos| > 1); truncated at ``max_steps`` (1200 =
120 s). On reset the next track is drawn by the appendix's eq. 15 (``road_sampling=
"priority"``): P(i) = exp(-n_i / kappa) / sum_j exp(-n_j / kappa), kappa = mean_j n_j, where
n_i is the number of steps the agent reached the last time track i was used (equal at start).
A seeded reset restarts that history with the RNG (``reset(seed=s)`` reproduces an episode
on a used env); unseeded resets keep it (docs/simulator.md, "Reset semantics").

``info`` carries TORCS's sensor names and units: ``trackPos`` (= 2 toMiddle / width),
``angle`` (track axis minus yaw, rad, in [-pi, pi]), ``speedX`` (km/h), ``distFromStart`` (m),
``distRaced`` (m), plus alpha, beta, pose, road.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.camera import TORCS_CAMERA, TORCS_CROP, CameraModel, CropSpec
from ..sim.vehicles import Car, CarParams
from ..sim.worlds import list_roads, load_world
from .camera_sim import CameraSim, ImageEffects, Labels
from .jackal import RoadCameraEnv

__all__ = ["TorcsLikeEnv", "priority_probabilities"]

REWARD_SCALE = 0.0002


def priority_probabilities(n_steps) -> np.ndarray:
    """Eq. 15: P(i) proportional to exp(-n_i / kappa) with kappa = mean(n); uniform if all 0."""
    n = np.asarray(n_steps, dtype=np.float64)
    kappa = n.mean()
    if kappa <= 0:
        return np.full(len(n), 1.0 / len(n))
    z = np.exp(-(n - n.min()) / kappa)
    return z / z.sum()


class TorcsLikeEnv(RoadCameraEnv):
    """The car on a set of tracks, one per episode.

    Args:
        roads: track names (``envs/torcs``); None = every training track.
        road_sampling: "priority" (eq. 15), "uniform" or "cycle".
        max_steps: episode limit (1200 = 120 s at 10 Hz).
        max_speed_kmh: top of the target-speed range.
        random_start: start at a random point of the track instead of the start line.
        effects, actuation_noise, low_dim, supersample, policy_sampling: as
            :class:`JackalLaneEnv`.
    """

    def __init__(self, roads=None, road_sampling: str = "priority", max_steps: int = 1200,
                 max_speed_kmh: float = 100.0, random_start: bool = False,
                 direction: str = "ccw", effects: ImageEffects | None = None,
                 actuation_noise: bool = True, low_dim: bool = False, supersample: int = 2,
                 params: CarParams | None = None, camera: CameraModel = TORCS_CAMERA,
                 crop: CropSpec = TORCS_CROP, render_mode: str | None = None, envs_dir=None,
                 policy_sampling: str = "nearest"):
        if road_sampling not in ("priority", "uniform", "cycle"):
            raise ValueError(f"road_sampling must be priority|uniform|cycle, got {road_sampling!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if isinstance(roads, str):
            roads = [roads]
        self.roads = list(roads) if roads else list_roads("torcs", "train", envs_dir)
        self.envs_dir = envs_dir
        self.road_sampling = road_sampling
        self.n_steps = np.zeros(len(self.roads))
        self.params = params or CarParams(max_speed_kmh=max_speed_kmh)
        self.camera, self.crop = camera, crop
        self.effects = ImageEffects(noise_std=1.0) if effects is None else effects
        self.actuation_noise, self.supersample = actuation_noise, supersample
        self.policy_sampling = policy_sampling
        self.direction = direction
        self.max_steps = int(max_steps)
        self.random_start = random_start
        self.low_dim = low_dim
        self.render_mode = render_mode
        self.action_low = np.array([-1.0, -1.0], np.float32)
        self.action_high = np.array([1.0, 1.0], np.float32)
        self.speed_high = 400.0
        self.last_action = np.zeros(2, np.float32)
        self._road_i = -1
        self._sims: dict[int, CameraSim] = {}
        self._use_road(0)
        self._make_spaces(low_dim)
        self.t = 0

    def _use_road(self, i: int) -> None:
        if i not in self._sims:
            world = load_world("torcs", self.roads[i], envs_dir=self.envs_dir)
            car = Car(self.params, grip=world.surface.grip)
            self._sims[i] = CameraSim(world, car, self.camera, self.crop, self.direction,
                                      self.effects, self.actuation_noise, self.supersample,
                                      window_m=15.0, background=150,
                                      policy_sampling=self.policy_sampling)
        self._road_i = i
        self.sim = self._sims[i]

    def road_probabilities(self) -> np.ndarray:
        """The probability of each track at the next reset."""
        if self.road_sampling == "priority":
            return priority_probabilities(self.n_steps)
        return np.full(len(self.roads), 1.0 / len(self.roads))

    def _speed_obs(self) -> float:
        return self.sim.vehicle.speed_kmh

    def restart_history(self) -> None:
        """Forget the eq. 15 history: every n_i back to 0 and the "cycle" order back to the
        first track, as in a new env (a seeded reset does this)."""
        self.n_steps = np.zeros(len(self.roads))
        self._road_i = -1
        self.t = 0

    def reset(self, *, seed=None, options=None):
        """Start an episode on the next track.

        ``seed`` given: the RNG is reseeded and the eq. 15 history restarted together
        (:meth:`restart_history`), so ``reset(seed=s)`` reproduces the same episodes on a
        used env as on a new one. ``seed`` None: the history persists (a curriculum over
        the run): the steps reached on the track just left become its n_i.
        ``options={"road": name}`` picks the track instead of drawing it.
        """
        if seed is not None:
            self.restart_history()
        elif self._road_i >= 0 and self.t > 0:
            self.n_steps[self._road_i] = self.t  # n_i of eq. 15: how far the agent got
        super().reset(seed=seed)
        options = options or {}
        if "road" in options:
            i = self.roads.index(options["road"])
        elif self.road_sampling == "cycle":
            i = (self._road_i + 1) % len(self.roads) if self.t > 0 else max(self._road_i, 0)
        else:
            i = int(self.np_random.choice(len(self.roads), p=self.road_probabilities()))
        self._use_road(i)
        s = float(self.np_random.uniform(0, self.sim.road.length)) if self.random_start else 0.0
        lab = self.sim.reset(self.np_random, s, 0.0, 0.0, 0.0)
        self.last_action = np.zeros(2, np.float32)
        self.t = 0
        self.dist_raced = 0.0
        self._s_prev = lab.s
        return self._obs(lab), self._info(lab)

    def _info(self, lab: Labels) -> dict:
        info = super()._info(lab)
        info.update(trackPos=lab.track_pos, angle=lab.angle, speedX=self.sim.vehicle.speed_kmh,
                    distFromStart=lab.s, distRaced=self.dist_raced)
        return info

    def step(self, action):
        a = np.clip(np.asarray(action, np.float32).reshape(2), -1.0, 1.0)
        lab = self.sim.step(a)
        L = self.sim.road.length
        ds = (lab.s - self._s_prev + L / 2) % L - L / 2
        self.dist_raced += ds
        self._s_prev = lab.s
        self.last_action = a
        self.t += 1
        v = self.sim.vehicle.speed_kmh
        reward = REWARD_SCALE * v * (math.cos(lab.beta) - abs(lab.alpha))
        terminated = abs(lab.track_pos) > 1.0
        truncated = self.t >= self.max_steps and not terminated
        return self._obs(lab), float(reward), terminated, truncated, self._info(lab)
