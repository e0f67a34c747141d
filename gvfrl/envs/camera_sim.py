"""The camera road-world simulation behind both gymnasium environments.

A :class:`CameraSim` owns one world (road + texture), a vehicle, a camera and the image
effects (camera shake in turns, exposure changes, motion blur, the robot's shadow, specular
glare, sensor noise). It knows nothing of gymnasium: the collector (bags), the evaluator and
the envs all drive it. The static room (lighting, carpet seams, clutter) is baked into the
world's texture by :func:`gvfrl.sim.scene.dress_world`; the effects here are per frame and
cheap: scalars, a stored mask per shadow direction, a small region for the glare, one box
blur.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..sim.camera import CameraModel, CropSpec, PixelGrid, Renderer
from ..sim.frame_fields import SHADOW_BINS, FieldGrid, centred_box, dilated_cells, rows_per_metre
from ..sim.road import Road, _query_one
from ..sim.worlds import World

__all__ = ["ImageEffects", "CameraSim", "Labels", "shake_margin"]

_BANK_PAD = 32
_SHAKE_CLIP = 0.03  # rad: shake pitch/roll limit (keeps the shaken grid inside the margin)
_NOISE_BIAS = 128  # noise banks are stored as uint8 noise + bias (noise clipped to +-127)
_SAMPLING = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR}
_GLARE_FLOOR = 150.0  # gray level above which a pixel shines (the tape, not the carpet)
_FIELD_GRIDS: dict = {}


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
    """Per-frame image effects. The fields after ``noise_std`` default to off (the TORCS-like
    world); :meth:`jackal` gives the Jackal's defaults (docs/simulator.md).

    shake: scale of the camera shake while turning (multiplies the surface's ``shake``,
    rad of pitch/roll per rad/s of yaw rate); brightness_std: std of the per-episode gain;
    brightness_drift: std of the per-step gain random walk; noise_std: sensor noise std
    (gray levels) at sensor resolution (the policy image gets it reduced by its downsampling).
    exposure_jump_hz: rate of sudden exposure changes (Hz, Poisson); exposure_jump_std: std
    of a jump's relative gain change; exposure_tau_s: time constant (s) with which the
    auto-exposure brings a jump back.
    motion_blur_s: exposure time (s): the image is box-blurred over the camera's motion in
    that time (yaw rate -> horizontal, forward speed -> vertical, in px at the image centre).
    robot_shadow: fraction of the window light the robot's body blocks in its shadow (needs a
    dressed world). glare: strength of the lamps' specular reflection on bright (tape) pixels
    (needs a dressed world); glare_radius: its Gaussian std on the floor (m).
    """

    shake: float = 1.0
    brightness_std: float = 0.06
    brightness_drift: float = 0.005
    noise_std: float = 2.0
    exposure_jump_hz: float = 0.0
    exposure_jump_std: float = 0.0
    exposure_tau_s: float = 1.5
    motion_blur_s: float = 0.0
    robot_shadow: float = 0.0
    glare: float = 0.0
    glare_radius: float = 0.05

    @classmethod
    def none(cls) -> "ImageEffects":
        return cls(shake=0.0, brightness_std=0.0, brightness_drift=0.0, noise_std=0.0)

    @classmethod
    def jackal(cls, **overrides) -> "ImageEffects":
        """The Jackal defaults: every condition on (docs/simulator.md quotes their source)."""
        kw = dict(exposure_jump_hz=0.05, exposure_jump_std=0.15, motion_blur_s=0.03,
                  robot_shadow=0.8, glare=0.9)
        kw.update(overrides)
        return cls(**kw)

    def validate(self, where: str = "effects") -> None:
        """Raise a ValueError naming the field for a negative value."""
        for name, v in dataclasses.asdict(self).items():
            if v < 0:
                raise ValueError(f"{where}.{name} must be >= 0, got {v}")
        if self.exposure_tau_s <= 0 or self.glare_radius <= 0:
            raise ValueError(f"{where}: exposure_tau_s and glare_radius must be > 0")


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
        self.exposure = 0.0  # relative gain of the current exposure jump (decays to 0)
        self.shake = (0.0, 0.0)
        self._banks: dict = {}
        effects.validate()
        self.dt = 1.0 / vehicle.p.control_hz
        self._fields = {True: None, False: None}  # where shadow and glare are evaluated
        self._glossy_near: dict = {}
        self._rows_per_m = rows_per_metre(camera, crop)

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
        self.exposure = 0.0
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
        if e.exposure_jump_hz:
            self.exposure *= math.exp(-self.dt / e.exposure_tau_s)
            if self.rng.random() < 1.0 - math.exp(-e.exposure_jump_hz * self.dt):
                self.exposure = max(-0.5, min(0.5, self.exposure
                                              + self.rng.normal(0.0, e.exposure_jump_std)))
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
        """The light effects on the rendered scene, then the camera's: robot shadow, glare,
        motion blur, then exposure gain and sensor noise in one saturating pass (the shake is
        applied before, in the geometry): ``out = sat(gain * blur(lit(img)) + noise)``."""
        scene = self.world.scene
        if scene is not None:
            img = self._robot_shadow(img, to_policy, scene)
            img = self._glare(img, to_policy, scene)
        img = self._motion_blur(img, to_policy)
        gain = self.gain * (1.0 + self.exposure)
        if self.effects.noise_std > 0:
            bank = self._noise_bank(img.shape, to_policy)
            k = int(self.rng.random() * _BANK_PAD * _BANK_PAD)  # one draw: both offsets
            dy, dx = divmod(k, _BANK_PAD)
            view = bank[dy:dy + img.shape[0], dx:dx + img.shape[1]]
            return cv2.addWeighted(img, gain, view, 1.0, -float(_NOISE_BIAS))
        if gain != 1.0:
            return cv2.convertScaleAbs(img, alpha=gain)
        return img

    # -- light and camera effects (per frame) ---------------------------------------------------
    def _field_grid(self, to_policy: bool) -> "FieldGrid":
        fg = self._fields[to_policy]
        if fg is None:  # shared by every sim with the same camera (with its stored masks)
            key = (self.camera, self.crop, self.supersample, to_policy)
            fg = _FIELD_GRIDS.get(key)
            if fg is None:
                fg = _FIELD_GRIDS[key] = (
                    FieldGrid.policy(self.camera, self.crop, self._policy_grid) if to_policy
                    else FieldGrid.sensor(self.camera, self.crop.factor))
            self._fields[to_policy] = fg
        return fg

    def shadow_bin(self) -> int:
        """The robot shadow's direction bin: the window's bearing in the vehicle frame,
        rounded to 1/64 turn (symmetric about 0, so the mirrored pose takes the mirrored bin)."""
        psi = self.world.scene.window_azimuth - self.vehicle.yaw
        return int(round(psi / (2 * math.pi / SHADOW_BINS))) % SHADOW_BINS

    def _robot_shadow(self, img: np.ndarray, to_policy: bool, scene) -> np.ndarray:
        """Multiply by the stored shadow mask of the current direction bin (if it is seen)."""
        depth = self.effects.robot_shadow * scene.window_share
        if depth <= 0:
            return img
        mask = self._field_grid(to_policy).stored_shadow_mask(
            self.shadow_bin(), scene.window_elevation, depth)
        if mask is None:
            return img
        if not to_policy:
            mask = cv2.resize(mask, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR)
        if img.ndim == 3:
            mask = cv2.merge([mask] * img.shape[2])
        return cv2.multiply(img, mask, scale=1.0 / 255.0)

    def _glare(self, img: np.ndarray, to_policy: bool, scene) -> np.ndarray:
        """Add the lamps' specular spots: ``img + glare * w * 2 * max(img - 150, 0)`` with ``w``
        a Gaussian (std ``glare_radius`` m, within 3 std) on the floor around each lamp's
        mirror point, so only bright (tape) pixels shine; nothing is computed when no spot is
        in view or no bright texel lies under it."""
        e = self.effects
        if e.glare <= 0 or not scene.lamps:
            return img
        x, y, yaw = self.pose
        c, s = math.cos(yaw), math.sin(yaw)
        cam = (x + self.camera.mount_x * c, y + self.camera.mount_x * s)
        fg = self._field_grid(to_policy)
        spots = []
        q = self.camera.mount_height / (self.camera.mount_height + scene.lamp_height)
        for lx, ly in scene.lamps:  # the lamp's mirror point (scene.specular_point, inlined)
            dx = cam[0] + (lx - cam[0]) * q - x
            dy = cam[1] + (ly - cam[1]) * q - y
            X, Y = c * dx + s * dy, -s * dx + c * dy  # vehicle frame
            if fg.sees(X, Y, 3 * e.glare_radius) and self._shines_near(
                    cam[0] + (lx - cam[0]) * q, cam[1] + (ly - cam[1]) * q, 3 * e.glare_radius):
                spots.append((X, Y))
        if not spots:
            return img
        w, box = fg.spots(spots, e.glare_radius)
        if w is None:
            return img
        r0, r1, c0, c1 = box
        if not to_policy:  # the coarse field's region, upsampled to sensor pixels
            f = fg.step
            r0, r1, c0, c1 = r0 * f, min(r1 * f, img.shape[0]), c0 * f, min(c1 * f, img.shape[1])
            if r1 <= r0 or c1 <= c0:
                return img
            w = cv2.resize(w, (c1 - c0, r1 - r0), interpolation=cv2.INTER_LINEAR)
        out = img.copy()
        roi = out[r0:r1, c0:c1]
        if roi.ndim == 3:
            w = cv2.merge([w] * roi.shape[2])
        # sat(I + 2 g w max(I - 150, 0)), in three saturating OpenCV passes
        over = cv2.subtract(roi, _GLARE_FLOOR)
        inc = cv2.multiply(over, w, scale=2.0 * e.glare, dtype=cv2.CV_32F)
        out[r0:r1, c0:c1] = cv2.add(roi, inc, dtype=cv2.CV_8U)
        return out

    def _shines_near(self, sx: float, sy: float, radius: float) -> bool:
        """Whether a glossy texel (tape) may lie within ``radius`` m (plus a policy pixel's
        reach) of the world point (sx, sy): a look-up in the room's glossy mask, pooled into
        2 cm cells and dilated by that reach (built once per world and radius)."""
        wd = self.world
        if wd.scene.glossy is None:
            return True
        near = self._glossy_near.get(radius)
        if near is None:
            near = self._glossy_near[radius] = dilated_cells(wd.scene.glossy, wd.res,
                                                              radius + 0.03)
        cells, cell = near
        i = int((wd.y1 - sy) / cell)
        j = int((sx - wd.x0) / cell)
        return 0 <= i < cells.shape[0] and 0 <= j < cells.shape[1] and bool(cells[i, j])

    def blur_kernel(self) -> tuple[int, int]:
        """(columns, rows) of the motion-blur box in policy pixels: the image moves
        ``|yaw rate| * t * f`` px sideways and ``v * t * rows_per_m`` px vertically (at the
        image centre) during the exposure time ``t``; rounded to whole policy pixels."""
        t = self.effects.motion_blur_s
        if t <= 0:
            return 1, 1
        f = self.crop.factor
        kx = int(round(abs(self.vehicle.omega) * t * self.camera.f / f))
        ky = int(round(abs(self.vehicle.v) * t * self._rows_per_m / f))
        return max(kx, 1), max(ky, 1)

    def _motion_blur(self, img: np.ndarray, to_policy: bool) -> np.ndarray:
        """Box blur over ``blur_kernel()`` policy pixels (``factor`` times as many sensor
        pixels on the sensor frame), centred on each pixel (so it does not shift the image)."""
        kx, ky = self.blur_kernel()
        if kx == 1 and ky == 1:
            return img
        if not to_policy:  # the same blur in sensor pixels
            kx, ky = kx * self.crop.factor, ky * self.crop.factor
        return cv2.sepFilter2D(img, -1, centred_box(kx), centred_box(ky),
                               borderType=cv2.BORDER_REPLICATE)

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
