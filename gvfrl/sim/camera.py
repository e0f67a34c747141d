"""Vehicle-mounted wide-angle camera over a flat world: every frame is one ``cv2.remap``.

On a flat floor every pixel sees a fixed ground point in the vehicle frame. The ground points
(X forward, Y left, m) of a pixel grid are computed once; for a pose (x, y, yaw) they map to
texture coordinates by a 2x3 affine transform (``cv2.transform``), and ``cv2.remap`` samples the
world's top-down texture there. Rays above the horizon or beyond ``max_range`` see the
background (a wall or the sky) as a constant.

Lens: pinhole with a one-parameter *division* model of radial distortion. For a distorted
normalised image point ``p_d`` (``r_d = |p_d|``) the undistorted point is
``p_u = p_d / (1 + k1 * r_d**2)``; ``k1 < 0`` gives barrel distortion, as a wide-angle lens.

Two render paths agree (tests check it): the full *sensor* frame (Jackal 1920x1080 BGR, as a
robot records it) and the *policy* observation at its final size (Jackal 120x60 gray = the
appendix's preprocessing of the sensor frame: centre crop 960x540, drop the top 60 rows,
downsample x8, gray), rendered directly from the sensor pixels it stands for, supersampled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["CameraModel", "CropSpec", "PixelGrid", "Renderer", "preprocess",
           "JACKAL_CAMERA", "JACKAL_CROP", "TORCS_CAMERA", "TORCS_CROP"]

_FAR = 1.0e7  # ground coordinate given to rays that see the background


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics (px), distortion and mounting (m, rad) of a camera on a vehicle.

    width, height: sensor size (px); f: focal length (px); k1: division-model distortion;
    mount_height: lens height above the floor (m); pitch: downward tilt (rad);
    mount_x: lens position ahead of the vehicle's reference point (m);
    max_range: ground beyond this distance (m) is not seen (background).
    """

    width: int = 1920
    height: int = 1080
    f: float = 760.0
    k1: float = -0.12
    mount_height: float = 0.32
    pitch: float = 0.42
    mount_x: float = 0.12
    max_range: float = 5.0

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0


@dataclass(frozen=True)
class CropSpec:
    """The policy image as a region of the sensor frame: crop, then downsample by ``factor``.

    The appendix: centre crop (crop_w x crop_h), then drop the ``top`` rows, then x8.
    """

    crop_w: int = 960
    crop_h: int = 540
    top: int = 60
    factor: int = 8

    def region(self, cam: CameraModel) -> tuple[int, int, int, int]:
        """(u0, v0, width, height) of the sensor region the policy image covers (px)."""
        u0 = (cam.width - self.crop_w) // 2
        v0 = (cam.height - self.crop_h) // 2 + self.top
        return u0, v0, self.crop_w, self.crop_h - self.top

    def out_size(self) -> tuple[int, int]:
        """(width, height) of the policy image (px)."""
        return self.crop_w // self.factor, (self.crop_h - self.top) // self.factor


# Jackal: 5 MP wide-angle camera recorded at full HD; policy 120x60 gray.
JACKAL_CAMERA = CameraModel()
JACKAL_CROP = CropSpec()
# TORCS-like car: driver's-eye camera; the policy image 128x64 has the horizon cropped out.
TORCS_CAMERA = CameraModel(width=512, height=384, f=230.0, k1=-0.05, mount_height=1.1,
                           pitch=0.10, mount_x=0.5, max_range=150.0)
TORCS_CROP = CropSpec(crop_w=512, crop_h=384, top=128, factor=4)


def preprocess(frame, crop: CropSpec = JACKAL_CROP) -> np.ndarray:
    """The appendix's preprocessing of a sensor frame: crop, drop top rows, downsample, gray.

    Args:
        frame: (H, W, 3) BGR or (H, W) gray uint8 sensor frame.
    Returns:
        (h, w) uint8 gray policy image (Jackal: 60 x 120).
    """
    h, w = frame.shape[:2]
    u0 = (w - crop.crop_w) // 2
    v0 = (h - crop.crop_h) // 2 + crop.top
    roi = frame[v0:v0 + crop.crop_h - crop.top, u0:u0 + crop.crop_w]
    ow, oh = crop.crop_w // crop.factor, (crop.crop_h - crop.top) // crop.factor
    small = cv2.resize(roi, (ow, oh), interpolation=cv2.INTER_AREA)
    if small.ndim == 3:
        small = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    return small


def _row_band(valid: np.ndarray) -> slice:
    """The smallest slice of rows containing every valid (ground-seeing) sample."""
    rows = np.flatnonzero(valid.any(axis=1))
    return slice(int(rows[0]), int(rows[-1]) + 1) if len(rows) else slice(0, 0)


class PixelGrid:
    """Ground points (vehicle frame, m) seen by a grid of sensor pixel positions.

    Args:
        cam: the camera; us, vs: 1-D arrays of sensor pixel coordinates (px, centres at
        integers) of the grid's columns and rows.
    """

    def __init__(self, cam: CameraModel, us: np.ndarray, vs: np.ndarray,
                 margin: int | tuple[int, int] = 0):
        us, vs = np.asarray(us, np.float64), np.asarray(vs, np.float64)
        mv, mu = (margin, margin) if np.isscalar(margin) else margin
        self.margin = (int(mv), int(mu))  # extra (rows, cols) of samples on each side
        # extra samples around the grid (same spacing) so that a shaken image can be
        # resampled from it; ``xy`` is the inner part, ``xy_full`` the whole
        du, dv = us[1] - us[0], vs[1] - vs[0]
        ku, kv = np.arange(1, mu + 1), np.arange(1, mv + 1)
        us = np.concatenate([us[0] - du * ku[::-1], us, us[-1] + du * ku])
        vs = np.concatenate([vs[0] - dv * kv[::-1], vs, vs[-1] + dv * kv])
        self.u0, self.du = float(us[0]), float(du)
        self.v0, self.dv = float(vs[0]), float(dv)
        uu, vv = np.meshgrid(us, vs)
        xd = (uu - cam.cx) / cam.f
        yd = (vv - cam.cy) / cam.f
        scale = 1.0 / (1.0 + cam.k1 * (xd * xd + yd * yd))
        xu, yu = xd * scale, yd * scale  # undistorted normalised coords (x right, y down)
        cp, sp = math.cos(cam.pitch), math.sin(cam.pitch)
        # ray = xu * right + yu * down + forward, in the vehicle frame (X fwd, Y left, Z up)
        rx = cp - yu * sp
        ry = -xu
        rz = -sp - yu * cp
        hit = rz < -1e-6
        t = np.where(hit, cam.mount_height / np.where(hit, -rz, 1.0), 0.0)
        X = cam.mount_x + t * rx
        Y = t * ry
        valid = hit & (np.hypot(X, Y) <= cam.max_range)
        self.xy_full = np.where(valid[..., None], np.stack([X, Y], -1), _FAR).astype(np.float32)
        inner = (slice(mv, uu.shape[0] - mv), slice(mu, uu.shape[1] - mu))
        self.xy = np.ascontiguousarray(self.xy_full[inner])
        self.valid = valid[inner]
        self.shape = self.xy.shape[:2]
        # the rows that see some ground (the others see only the background: not rendered)
        self.band, self.band_full = _row_band(self.valid), _row_band(valid)

    def sample_affine(self, A: np.ndarray, inner: bool = False) -> np.ndarray:
        """A sensor-pixel affine ``A`` (inverse map, sensor px -> sensor px) expressed in the
        full grid's sample indices (margin included): for warping an image rendered from
        ``xy_full`` as the sensor frame is warped. ``inner=True``: the destination is the
        inner grid (indices without the margin), so one ``warpAffine`` both warps and crops.

        With sample (col j, row i) at sensor (u0 + du j, v0 + dv i), the map is
        ``S^-1 A S``, written out in scalars (this runs every shaken frame)."""
        (a00, a01, a02), (a10, a11, a12) = A.tolist()
        du, dv, u0, v0 = self.du, self.dv, self.u0, self.v0
        m00, m01 = a00, a01 * dv / du
        m10, m11 = a10 * du / dv, a11
        m02 = (a00 * u0 + a01 * v0 + a02 - u0) / du
        m12 = (a10 * u0 + a11 * v0 + a12 - v0) / dv
        if inner:  # destination index q is full index q + margin
            mv, mu = self.margin
            m02 += m00 * mu + m01 * mv
            m12 += m10 * mu + m11 * mv
        return np.array([[m00, m01, m02], [m10, m11, m12]])

    @classmethod
    def sensor(cls, cam: CameraModel) -> "PixelGrid":
        """Every pixel of the full sensor frame."""
        return cls(cam, np.arange(cam.width), np.arange(cam.height))

    @classmethod
    def policy(cls, cam: CameraModel, crop: CropSpec, supersample: int = 2,
               margin: int | tuple[int, int] = 0) -> "PixelGrid":
        """Sample points of the policy image: ``supersample``^2 per output pixel, spread over
        the ``factor`` x ``factor`` sensor block the output pixel averages."""
        u0, v0, w, h = crop.region(cam)
        step = crop.factor / supersample
        us = u0 + (np.arange(w // crop.factor * supersample) + 0.5) * step - 0.5
        vs = v0 + (np.arange(h // crop.factor * supersample) + 0.5) * step - 0.5
        return cls(cam, us, vs, margin)


class Renderer:
    """Renders a world's texture through a :class:`PixelGrid` for a vehicle pose.

    Args:
        texture: (H, W) gray or (H, W, 3) BGR uint8 top-down texture.
        x0, y1, res: texture origin and resolution (see :class:`gvfrl.sim.worlds.World`).
        background: gray level (or BGR) of whatever lies beyond the floor / above the horizon.
    """

    def __init__(self, texture: np.ndarray, x0: float, y1: float, res: float, background=110):
        self.texture = texture
        self.x0, self.y1, self.res = x0, y1, res
        if texture.ndim == 3 and np.isscalar(background):
            background = (background,) * 3
        self.background = background
        self._bgra = None  # colour textures are sampled as BGRA (built on first use)
        self._backdrops: dict = {}

    def affine(self, x: float, y: float, yaw: float) -> np.ndarray:
        """2x3 matrix from vehicle-frame ground points (m) to texture (col, row) for a pose."""
        c, s, k = math.cos(yaw), math.sin(yaw), 1.0 / self.res
        return np.array([
            [c * k, -s * k, (x - self.x0) * k - 0.5],
            [-s * k, -c * k, (self.y1 - y) * k - 0.5],
        ], dtype=np.float64)

    def render(self, grid: PixelGrid, x: float, y: float, yaw: float, full: bool = False,
               interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
        """The image the grid's pixels see from pose (x, y, yaw) (m, m, rad): the inner grid,
        or with ``full`` the grid with its margin; ``interpolation`` is the texture lookup
        (``cv2.INTER_LINEAR`` or ``cv2.INTER_NEAREST``). Rows that see only the background
        are filled, not sampled."""
        xy, band = (grid.xy_full, grid.band_full) if full else (grid.xy, grid.band)
        if band.start == 0 and band.stop == len(xy):
            return self._sample(xy, x, y, yaw, interpolation)
        shape = xy.shape[:2] + self.texture.shape[2:]
        bg = self._backdrops.get(shape)
        if bg is None:  # a frame of pure background, copied from (a memcpy, not a broadcast)
            bg = self._backdrops[shape] = np.full(shape, self.background, np.uint8)
        out = np.empty(shape, np.uint8)
        out[:band.start] = bg[:band.start]
        out[band.stop:] = bg[band.stop:]
        if band.stop > band.start:
            self._sample(xy[band], x, y, yaw, interpolation, out[band])
        return out

    def _sample(self, xy: np.ndarray, x: float, y: float, yaw: float, interpolation: int,
                out: np.ndarray | None = None) -> np.ndarray:
        maps = cv2.transform(xy, self.affine(x, y, yaw))
        if self.texture.ndim == 2:
            return cv2.remap(self.texture, maps, None, interpolation, dst=out,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=self.background)
        # colour: OpenCV's remap is about 1.5x faster on 4 channels than on 3
        if self._bgra is None:
            self._bgra = cv2.cvtColor(self.texture, cv2.COLOR_BGR2BGRA)
        img = cv2.remap(self._bgra, maps, None, interpolation, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=tuple(self.background) + (255,))
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR, dst=out)
