"""The camera road-world simulation behind both gymnasium environments.

A :class:`CameraSim` owns one world (road + texture), a vehicle, a camera and the image
effects (camera shake in turns, brightness variation, sensor noise). It knows nothing of
gymnasium: the collector (bags), the evaluator and the envs all drive it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..sim.camera import CameraModel, CropSpec, PixelGrid, Renderer
from ..sim.road import Road, _query_one
from ..sim.worlds import World

__all__ = ["ImageEffects", "CameraSim", "Labels", "shake_margin"]

_BANK_PAD = 32
_SHAKE_CLIP = 0.03  # rad: shake pitch/roll limit (keeps the shaken grid inside the margin)
_NOISE_BIAS = 128  # noise banks are stored as uint8 noise + bias (noise clipped to +-127)
_SAMPLING = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR}


def shake_margin(camera: CameraModel, crop: CropSpec, supersample: int,
                 clip: float = _SHAKE_CLIP) -> tuple[int, int]:
    """(rows, cols) of policy-grid samples needed around the image so that a shake of up to
    ``clip`` rad of pitch and roll (see ``CameraSim._shake_affine``) stays inside the grid,
    plus one sample for the bilinear warp."""
    u0, v0, w, h = crop.region(camera)
    ru = max(abs(u0 - camera.cx), abs(u0 + w - camera.cx))  # px from the optical centre
    rv = max(abs(v0 - camera.cy), abs(v0 + h - camera.cy))
    step = crop.factor / supersample  # sensor px per sample
    dv = camera.f * clip + math.sin(clip) * ru + (1 - math.cos(clip)) * rv
    du = math.sin(clip) * rv + (1 - math.cos(clip)) * ru
    return math.ceil(dv / step) + 1, math.ceil(du / step) + 1


@dataclass(frozen=True)
class ImageEffects:
    """Per-frame image effects.

    shake: scale of the camera shake while turning (multiplies the surface's ``shake``,
    rad of pitch/roll per rad/s of yaw rate); brightness_std: std of the per-episode gain;
    brightness_drift: std of the per-step gain random walk; noise_std: sensor noise std
    (gray levels) at sensor resolution (the policy image gets it reduced by its downsampling).
    """

    shake: float = 1.0
    brightness_std: float = 0.06
    brightness_drift: float = 0.005
    noise_std: float = 2.0

    @classmethod
    def none(cls) -> "ImageEffects":
        return cls(shake=0.0, brightness_std=0.0, brightness_drift=0.0, noise_std=0.0)


@dataclass
class Labels:
    """Ground truth at the current pose: offset (m, + left), alpha, beta (rad), track_pos and
    angle (TORCS's unclipped conventions), s (m along the road), index (nearest waypoint)."""

    offset: float
    alpha: float
    beta: float
    track_pos: float
    angle: float
    s: float
    index: int


class CameraSim:
    """World + vehicle + camera.

    Args:
        world: the World (its road is in file order = counter-clockwise for the built-in sets).
        vehicle: a :class:`~gvfrl.sim.vehicles.Jackal` or :class:`~gvfrl.sim.vehicles.Car`.
        camera, crop: sensor model and the policy image's region.
        direction: "ccw" drives the file order, "cw" the reverse.
        effects: image effects; actuation_noise: vehicle noise on/off.
        supersample: policy render samples per output pixel per axis.
        policy_sampling: texture lookup of the policy render's samples, "nearest" (default:
            2.5x cheaper) or "linear" (bilinear); the supersampling averages them either way.
        window_m: half width (m) of the local nearest-waypoint search that tracks the vehicle.
        background: gray level beyond the floor / above the horizon.
    """

    def __init__(self, world: World, vehicle, camera: CameraModel, crop: CropSpec,
                 direction: str = "ccw", effects: ImageEffects = ImageEffects(),
                 actuation_noise: bool = True, supersample: int = 2, window_m: float = 0.5,
                 background: int = 120, policy_sampling: str = "nearest"):
        if direction not in ("ccw", "cw"):
            raise ValueError(f"direction must be 'ccw' or 'cw', got {direction!r}")
        if policy_sampling not in _SAMPLING:
            raise ValueError(f"policy_sampling must be one of {sorted(_SAMPLING)}, "
                             f"got {policy_sampling!r}")
        self.policy_sampling = policy_sampling
        self._policy_interp = _SAMPLING[policy_sampling]
        self.world = world
        self.road: Road = world.road if direction == "ccw" else world.road.reversed()
        self.direction = direction
        self.vehicle = vehicle
        self.camera, self.crop = camera, crop
        self.effects = effects
        self.actuation_noise = actuation_noise
        self.supersample = int(supersample)
        self.window = max(int(math.ceil(window_m / self.road.spacing)), 3)
        self._gray = Renderer(world.gray, world.x0, world.y1, world.res, background)
        self._color = (Renderer(world.texture, world.x0, world.y1, world.res, background)
                       if world.texture is not None else None)
        self._policy_grid = PixelGrid.policy(camera, crop, self.supersample,
                                             margin=shake_margin(camera, crop, self.supersample))
        self._sensor_grid = None  # built on first use (2 M pixels)
        self.out_w, self.out_h = crop.out_size()
        self.rng = np.random.default_rng()
        self.index = 0
        self.gain = 1.0
        self.shake = (0.0, 0.0)
        self._banks: dict = {}

    # -- state ---------------------------------------------------------------------------------
    @property
    def pose(self) -> tuple[float, float, float]:
        v = self.vehicle
        return v.x, v.y, v.yaw

    @property
    def speed(self) -> float:
        """Current speed (m/s)."""
        return self.vehicle.v

    def reset(self, rng: np.random.Generator, s: float = 0.0, offset: float = 0.0,
              heading: float = 0.0, speed: float = 0.0) -> Labels:
        """Place the vehicle ``s`` m along the road, ``offset`` m left of the centre, at
        ``heading`` rad from the road direction, moving at ``speed`` (vehicle units)."""
        self.rng = rng
        p, hd = self.road.point_at(s)
        x = p[0] - offset * math.sin(hd)
        y = p[1] + offset * math.cos(hd)
        self.vehicle.reset(x, y, hd + heading, speed)
        self.index = int(self.road.nearest_index(np.array([[x, y]]))[0])
        e = self.effects
        self.gain = 1.0 + (rng.normal(0.0, e.brightness_std) if e.brightness_std else 0.0)
        self.shake = (0.0, 0.0)
        return self.labels()

    def step(self, action) -> Labels:
        """Advance one control period (physics substeps) with ``action``; no rendering."""
        rng = self.rng if self.actuation_noise else None
        self.vehicle.step(float(action[0]), float(action[1]), rng)
        lab = self.labels()
        e = self.effects
        if e.brightness_drift:
            self.gain = min(1.4, max(0.6, self.gain + self.rng.normal(0.0, e.brightness_drift)))
        amp = e.shake * self.world.surface.shake * abs(self.vehicle.omega)
        if amp > 0:
            c = _SHAKE_CLIP
            self.shake = (min(c, max(-c, self.rng.normal(0.0, amp))),
                          min(c, max(-c, self.rng.normal(0.0, amp))))
        else:
            self.shake = (0.0, 0.0)
        return lab

    def labels(self) -> Labels:
        """Ground-truth lane centeredness and road angle at the current pose (eq. 13)."""
        x, y, yaw = self.pose
        i, off, _, ang, s = _query_one(self.road, x, y, yaw, self.index, self.window)
        self.index = i
        H = self.road.half_width
        tp = off / H
        return Labels(offset=off, alpha=max(-1.0, min(1.0, tp)),
                      beta=max(-math.pi / 2, min(math.pi / 2, ang)),
                      track_pos=tp, angle=ang, s=s, index=i)

    # -- rendering -----------------------------------------------------------------------------
    def _shake_affine(self) -> np.ndarray | None:
        """The current shake as an inverse image-space affine of the sensor frame (sensor
        px): roll about the optical centre (as ``cv2.getRotationMatrix2D``) and a vertical
        shift of f * pitch."""
        pitch, roll = self.shake
        if pitch == 0.0 and roll == 0.0:
            return None
        cam = self.camera
        c, s = math.cos(roll), math.sin(roll)
        cx, cy = cam.cx, cam.cy
        return np.array([[c, s, (1 - c) * cx - s * cy],
                         [-s, c, s * cx + (1 - c) * cy + cam.f * pitch]])

    def _finish(self, img: np.ndarray, to_policy: bool) -> np.ndarray:
        """Brightness gain and sensor noise in one saturating pass (the shake is applied
        before, in the geometry): ``out = sat(gain * img + noise)``."""
        if self.effects.noise_std > 0:
            bank = self._noise_bank(img.shape, to_policy)
            k = int(self.rng.random() * _BANK_PAD * _BANK_PAD)  # one draw: both offsets
            dy, dx = divmod(k, _BANK_PAD)
            view = bank[dy:dy + img.shape[0], dx:dx + img.shape[1]]
            return cv2.addWeighted(img, self.gain, view, 1.0, -float(_NOISE_BIAS))
        if self.gain != 1.0:
            return cv2.convertScaleAbs(img, alpha=self.gain)
        return img

    def _noise_bank(self, shape, to_policy: bool) -> np.ndarray:
        """A fixed field of sensor noise (gray levels, stored as uint8 noise + ``_NOISE_BIAS``),
        larger than the image by ``_BANK_PAD`` px; each frame adds a randomly offset window of
        it (cheap, and its per-pixel statistics are those of fresh Gaussian noise)."""
        key = (shape, to_policy)
        bank = self._banks.get(key)
        if bank is None:
            sd = self.effects.noise_std / (self.crop.factor if to_policy else 1.0)
            big = (shape[0] + _BANK_PAD, shape[1] + _BANK_PAD) + tuple(shape[2:])
            g = np.random.default_rng(12345)
            noise = np.clip(np.round(g.normal(0.0, sd, big)), 1 - _NOISE_BIAS, 255 - _NOISE_BIAS)
            bank = (noise + _NOISE_BIAS).astype(np.uint8)
            self._banks[key] = bank
        return bank

    def render_policy(self) -> np.ndarray:
        """The policy observation (h, w) uint8 gray, rendered directly at its final size."""
        x, y, yaw = self.pose
        A = self._shake_affine()
        grid = self._policy_grid
        if A is None:
            img = self._gray.render(grid, x, y, yaw, interpolation=self._policy_interp)
        else:
            # render the grid with its margin, then warp it by the shake in sample coordinates
            # (the sensor frame's warp, resampled at the policy's sample spacing) straight into
            # the inner grid: one warpAffine warps and crops
            full = self._gray.render(grid, x, y, yaw, True, self._policy_interp)
            img = cv2.warpAffine(full, grid.sample_affine(A, inner=True),
                                 (grid.shape[1], grid.shape[0]),
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                 borderMode=cv2.BORDER_REPLICATE)
        if self.supersample > 1:
            img = cv2.resize(img, (self.out_w, self.out_h), interpolation=cv2.INTER_AREA)
        return self._finish(img, to_policy=True)

    def render_sensor(self) -> np.ndarray:
        """The full sensor frame as a robot records it: (H, W, 3) BGR (gray worlds: gray
        replicated) uint8. The texture lookup is bilinear; the camera shake is applied to
        whole sensor pixels (nearest: 3.5x cheaper than bilinear at full HD, and the shift it
        rounds is at most half a sensor pixel, 1/16 of a Jackal policy pixel)."""
        if self._sensor_grid is None:
            self._sensor_grid = PixelGrid.sensor(self.camera)
        x, y, yaw = self.pose
        r = self._color or self._gray
        img = r.render(self._sensor_grid, x, y, yaw)
        A = self._shake_affine()
        if A is not None:
            img = cv2.warpAffine(img, A, (img.shape[1], img.shape[0]),
                                 flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                 borderMode=cv2.BORDER_REPLICATE)
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        return self._finish(img, to_policy=False)
