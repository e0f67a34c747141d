"""``gvfrl/JackalLane-v0``: a Jackal driving a taped lane on carpet, seen by its camera.

Observation (``gymnasium.spaces.Dict``): ``pixels`` uint8 (1, 60, 120) gray image,
``speed`` (1,) m/s, ``last_action`` (2,) [steer rad, target speed m/s]; with ``low_dim=True``
also ``lowdim`` (2,) = [alpha, beta] (the DDPG-LowDim style baseline input).
Action: [steer in [-pi/2, pi/2] rad, target speed in [0, max_speed] m/s].
Reward per step: ``v * (cos beta - |alpha|)`` with v the speed (m/s) (see docs/simulator.md).
Terminated when the vehicle leaves the lane (|offset| > H, i.e. unclipped |alpha| > 1);
truncated at ``time_limit`` seconds. ``info``: alpha, beta, offset, track_pos, angle, pose,
speed, s, road, direction.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..sim.camera import JACKAL_CAMERA, JACKAL_CROP, CameraModel, CropSpec
from ..sim.scene import SceneConfig, dress_world
from ..sim.vehicles import Jackal, JackalParams
from ..sim.worlds import load_world
from .camera_sim import CameraSim, ImageEffects, Labels

__all__ = ["RoadCameraEnv", "JackalLaneEnv"]


class RoadCameraEnv(gym.Env):
    """Shared gymnasium plumbing of the two camera road worlds."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    action_low: np.ndarray
    action_high: np.ndarray
    speed_high: float

    def _make_spaces(self, low_dim: bool) -> None:
        h, w = self.sim.out_h, self.sim.out_w
        obs = {
            "pixels": spaces.Box(0, 255, (1, h, w), np.uint8),
            "speed": spaces.Box(0.0, self.speed_high, (1,), np.float32),
            "last_action": spaces.Box(self.action_low, self.action_high, dtype=np.float32),
        }
        if low_dim:
            obs["lowdim"] = spaces.Box(np.array([-1.0, -math.pi / 2], np.float32),
                                       np.array([1.0, math.pi / 2], np.float32))
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(self.action_low, self.action_high, dtype=np.float32)

    def _obs(self, lab: Labels) -> dict:
        img = self.sim.render_policy()
        self._last_frame = img
        obs = {
            "pixels": img[None],
            "speed": np.array([min(self._speed_obs(), self.speed_high)], np.float32),
            "last_action": self.last_action.copy(),
        }
        if self.low_dim:
            obs["lowdim"] = np.array([lab.alpha, lab.beta], np.float32)
        return obs

    def _info(self, lab: Labels) -> dict:
        x, y, yaw = self.sim.pose
        return {
            "alpha": lab.alpha, "beta": lab.beta, "offset": lab.offset,
            "track_pos": lab.track_pos, "angle": lab.angle, "s": lab.s,
            "pose": np.array([x, y, yaw]), "speed": self._speed_obs(),
            "road": self.sim.world.name, "direction": self.sim.direction,
        }

    def render(self):
        if self.render_mode == "rgb_array":
            frame = getattr(self, "_last_frame", None)
            if frame is None:
                frame = self.sim.render_policy()
            return np.repeat(frame[..., None], 3, axis=2)
        return None

    def _speed_obs(self) -> float:  # vehicle units
        return self.sim.speed


class JackalLaneEnv(RoadCameraEnv):
    """The simulated Jackal on one road.

    Args:
        road: a road of ``envs/jackal`` (e.g. "rectangle_round", "oval-D").
        direction: "ccw" or "cw".
        carpet: floor surface ("carpet_a" / "carpet_b"); None keeps the road file's.
        max_speed: the target-speed action's upper bound (m/s).
        time_limit: episode length (s); the paper's test runs last 300 s.
        start_s, start_offset, start_heading: start pose along the road (m), left of the
            centre (m) and relative to the road direction (rad); ``random_start`` draws them.
        effects: per-frame image effects (None: ``ImageEffects.jackal()``, every condition
            on); actuation_noise: vehicle noise.
        scene: the room baked into the floor texture (lighting, carpet strips and seams,
            furniture, clutter; :class:`gvfrl.sim.scene.SceneConfig`, default on); None = the
            plain taped carpet.
        low_dim: add ``lowdim`` = [alpha, beta] to the observation.
        mirror: drive the mirror image of the world (tests the flip augmentation's premise).
        supersample: policy render supersampling.
        policy_sampling: the policy render's texture lookup, "nearest" or "linear".
    """

    def __init__(self, road: str = "rectangle_round", direction: str = "ccw",
                 carpet: str | None = None, max_speed: float = 0.6, time_limit: float = 300.0,
                 start_s: float = 0.0, start_offset: float = 0.0, start_heading: float = 0.0,
                 random_start: bool = False, effects: ImageEffects | None = None,
                 actuation_noise: bool = True, low_dim: bool = False, mirror: bool = False,
                 supersample: int = 2, params: JackalParams = JackalParams(),
                 camera: CameraModel = JACKAL_CAMERA, crop: CropSpec = JACKAL_CROP,
                 render_mode: str | None = None, envs_dir=None, policy_sampling: str = "nearest",
                 scene: SceneConfig | None = SceneConfig()):
        if max_speed <= 0:
            raise ValueError(f"max_speed must be > 0 m/s, got {max_speed}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        world = load_world("jackal", road, surface=carpet, envs_dir=envs_dir)
        if scene is not None:
            world = dress_world(world, scene)
        if mirror:
            world = world.mirrored()
        vehicle = Jackal(params, yaw_slip=world.surface.yaw_slip,
                         yaw_slip_per_speed=world.surface.yaw_slip_per_speed)
        self.sim = CameraSim(world, vehicle, camera, crop, direction,
                             ImageEffects.jackal() if effects is None else effects,
                             actuation_noise, supersample, window_m=0.5,
                             policy_sampling=policy_sampling)
        self.action_low = np.array([-math.pi / 2, 0.0], np.float32)
        self.action_high = np.array([math.pi / 2, max_speed], np.float32)
        self.speed_high = float(params.max_speed)
        self.max_speed = float(max_speed)
        self.max_steps = int(round(time_limit * params.control_hz))
        self.start = (start_s, start_offset, start_heading)
        self.random_start = random_start
        self.low_dim = low_dim
        self.render_mode = render_mode
        self.dt = 1.0 / params.control_hz
        self.last_action = np.zeros(2, np.float32)
        self._make_spaces(low_dim)

    @property
    def road(self):
        """The road in the driving direction."""
        return self.sim.road

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        s, off, hd = self.start
        if self.random_start:
            s = float(self.np_random.uniform(0.0, self.sim.road.length))
            off = float(self.np_random.uniform(-0.1, 0.1))
            hd = float(self.np_random.uniform(-0.2, 0.2))
        lab = self.sim.reset(self.np_random, s, off, hd, 0.0)
        self.last_action = np.zeros(2, np.float32)
        self.t = 0
        return self._obs(lab), self._info(lab)

    def step(self, action):
        a = np.clip(np.asarray(action, np.float32).reshape(2), self.action_low, self.action_high)
        lab = self.sim.step(a)
        self.last_action = a
        self.t += 1
        v = self.sim.speed
        reward = v * (math.cos(lab.beta) - abs(lab.alpha))
        terminated = abs(lab.track_pos) > 1.0
        truncated = self.t >= self.max_steps and not terminated
        return self._obs(lab), float(reward), terminated, truncated, self._info(lab)
