"""Where the per-frame light effects of :class:`gvfrl.envs.camera_sim.CameraSim` are drawn.

A :class:`FieldGrid` holds the floor points (vehicle frame, m) seen by the pixels of an image
(the policy image's pixel centres, or a coarse grid of the sensor frame that is upsampled),
the camera model run forwards (floor point -> pixel), the grid's local scale, the robot's
shadow masks (one per direction, stored) and the glare's Gaussian spots. Lengths m, angles
rad, pixels px.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from .camera import CameraModel, CropSpec, PixelGrid

__all__ = ["SHADOW_BINS", "FieldGrid", "centred_box", "dilated_cells", "rows_per_metre"]

SHADOW_BINS = 64  # robot shadow directions (stored masks)
ROBOT_BOX = (0.254, 0.215)  # m, half length and half width of the Jackal's body
ROBOT_HEIGHT = 0.3  # m, height of the body and camera mount that casts the shadow
SHADOW_SOFT = 0.03  # m, penumbra of the robot's shadow


def rows_per_metre(camera: CameraModel, crop: CropSpec) -> float:
    """Sensor rows the floor at the centre of the policy region moves per metre the vehicle
    drives forward (the vertical motion blur's scale)."""
    u0, v0, w, h = crop.region(camera)
    vc = v0 + h / 2.0
    g = PixelGrid(camera, np.array([camera.cx, camera.cx + 1]), np.array([vc, vc + 1.0]))
    dX = abs(float(g.xy[1, 0, 0] - g.xy[0, 0, 0]))
    return 1.0 / dX if dX > 0 else 0.0


def dilated_cells(glossy: np.ndarray, res: float, reach: float, cell: float = 0.02):
    """(cells, cell): the bool mask ``glossy`` (texels of ``res`` m) pooled into cells of
    ``cell`` m (any glossy texel) and dilated by ``reach`` m (plus a cell)."""
    k = max(int(round(cell / res)), 1)
    h, w = glossy.shape
    pad = np.zeros((-(-h // k) * k, -(-w // k) * k), np.uint8)
    pad[:h, :w] = glossy
    pooled = pad.reshape(pad.shape[0] // k, k, pad.shape[1] // k, k).max(axis=(1, 3))
    n = int(math.ceil(reach / (k * res))) + 1
    cells = cv2.dilate(pooled, np.ones((2 * n + 1, 2 * n + 1), np.uint8))
    return cells.astype(bool), k * res


@functools.lru_cache(maxsize=64)
def centred_box(k: int) -> np.ndarray:
    """A box filter of length ``k`` px centred on the pixel: ``k`` taps for odd ``k``,
    ``k + 1`` taps with half-weight ends for even ``k`` (float32, sums to 1)."""
    if k % 2:
        return np.full(k, 1.0 / k, np.float32)
    ker = np.full(k + 1, 1.0 / k, np.float32)
    ker[0] = ker[-1] = 0.5 / k
    return ker


class FieldGrid:
    """Ground points (vehicle frame, m) at which the shadow and glare are evaluated: the
    policy image's pixel centres (the mean of each pixel's samples), or for the sensor frame
    a grid every ``step`` sensor px (upsampled to the frame)."""

    def __init__(self, camera: CameraModel, xy: np.ndarray, step: int, u0: float, du: float,
                 v0: float, dv: float):
        self.camera = camera
        self.xy = xy.astype(np.float32)
        self.step = step
        self.u0, self.du, self.v0, self.dv = u0, du, v0, dv  # grid index -> sensor px
        ok = self.xy[..., 0] < 1e6
        X = self.xy[..., 0][ok]
        self.x_min, self.x_max = (float(X.min()), float(X.max())) if X.size else (0.0, 0.0)
        slope = np.abs(self.xy[..., 1][ok]) / np.maximum(X, 1e-3)
        self.slope = float(slope.max()) if X.size else 0.0
        self._masks: dict = {}
        self._rows = np.arange(self.xy.shape[0], dtype=np.float32)
        self._cols = np.arange(self.xy.shape[1], dtype=np.float32)
        # local scale at the centre column: grid rows per m of floor along X, and grid columns
        # per m across the floor divided by X (the lateral scale falls as 1 / X)
        mid = self.xy.shape[1] // 2
        Xc = self.xy[:, mid, 0].astype(np.float64)
        seen = Xc < 1e6
        dX = np.abs(np.gradient(np.where(seen, Xc, np.nan)))
        self.rows_per_m = np.where(seen & (dX > 0), 1.0 / np.where(dX > 0, dX, 1.0), 0.0)
        dY = np.abs(self.xy[:, mid + 1, 1].astype(np.float64) - self.xy[:, mid, 1])
        self.cols_per_m = np.where(seen & (dY > 0), 1.0 / (np.where(dY > 0, dY, 1.0)
                                                           * np.where(seen, Xc, 1.0)), 0.0)

    @classmethod
    def policy(cls, camera, crop, grid: PixelGrid) -> "FieldGrid":
        ss = int(round(crop.factor / grid.du))
        h, w = grid.shape
        xy = grid.xy.reshape(h // ss, ss, w // ss, ss, 2).astype(np.float64)
        far = (xy >= 1e6).any(axis=(1, 3))
        mean = xy.mean(axis=(1, 3))
        mean[far] = 1e7
        f = crop.factor
        # output pixel j's centre: the mean of its ss samples (sensor px)
        u_first = grid.u0 + grid.margin[1] * grid.du + (ss - 1) * grid.du / 2.0
        v_first = grid.v0 + grid.margin[0] * grid.dv + (ss - 1) * grid.dv / 2.0
        return cls(camera, mean, 1, u_first, f, v_first, f)

    @classmethod
    def sensor(cls, camera, step: int) -> "FieldGrid":
        us = np.arange(camera.width // step) * step + (step - 1) / 2.0
        vs = np.arange(camera.height // step) * step + (step - 1) / 2.0
        return cls(camera, PixelGrid(camera, us, vs).xy, step, us[0], step, vs[0], step)

    def sees(self, X: float, Y: float, pad: float) -> bool:
        """Whether a floor point (vehicle frame, m) lies near the visible ground."""
        return self.x_min - pad <= X <= self.x_max + pad and abs(Y) <= self.slope * X + pad

    def stored_shadow_mask(self, k: int, elevation: float, depth: float):
        """:meth:`shadow_mask` of direction bin ``k`` (of ``SHADOW_BINS``), computed once."""
        key = (k, elevation, depth)
        if key not in self._masks:
            self._masks[key] = self.shadow_mask(2 * math.pi * k / SHADOW_BINS, elevation, depth)
        return self._masks[key]

    def shadow_mask(self, psi: float, elevation: float, depth: float):
        """uint8 mask (255 = lit) of the robot's shadow, cast away from a light at bearing
        ``psi`` (rad, vehicle frame) and ``elevation`` (rad); None when none of it is seen.
        The shadow is the body's footprint swept by ``h / tan(elevation)`` away from the
        light, with a soft edge."""
        hx, hy = ROBOT_BOX
        box = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        d = -ROBOT_HEIGHT / math.tan(elevation) * np.array([math.cos(psi), math.sin(psi)])
        hull = cv2.convexHull(np.vstack([box, box + d]).astype(np.float32))[:, 0].astype(float)
        # signed distance to a convex polygon: the largest outward edge distance
        a, b = hull, np.roll(hull, -1, axis=0)
        e = b - a
        area = np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])
        n = np.stack([e[:, 1], -e[:, 0]], 1) * (1.0 if area > 0 else -1.0)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        xy = self.xy.astype(np.float64)
        sd = np.max(xy @ n.T - np.sum(n * a, axis=1), axis=-1)
        inside = 1.0 / (1.0 + np.exp(np.clip(sd / SHADOW_SOFT, -50, 50)))
        mask = 1.0 - depth * inside
        if mask.min() > 0.998:
            return None
        return np.clip(np.round(255.0 * mask), 0, 255).astype(np.uint8)

    def project(self, X: float, Y: float) -> tuple[float, float]:
        """Grid (column, row) where the floor point (X, Y) (vehicle frame, m) is seen: the
        camera model of :class:`PixelGrid` run forwards (pinhole, then the division model's
        distortion solved for the distorted radius)."""
        cam = self.camera
        cp, sp = math.cos(cam.pitch), math.sin(cam.pitch)
        px, py, pz = X - cam.mount_x, Y, -cam.mount_height
        zc = px * cp - pz * sp  # along the optical axis
        if zc <= 1e-6:
            return -1e9, -1e9
        xu, yu = -py / zc, (-px * sp - pz * cp) / zc
        ru = math.hypot(xu, yu)
        k = cam.k1
        if ru > 0 and k != 0:
            disc = 1.0 - 4.0 * k * ru * ru
            if disc < 0:
                return -1e9, -1e9
            rd = (1.0 - math.sqrt(disc)) / (2.0 * k * ru)
            xu, yu = xu * rd / ru, yu * rd / ru
        u, v = cam.cx + cam.f * xu, cam.cy + cam.f * yu
        return (u - self.u0) / self.du, (v - self.v0) / self.dv

    def spots(self, spots, radius: float):
        """Gaussian spots of std ``radius`` m on the floor at points (vehicle frame), drawn in
        grid coordinates: each is projected into the grid and given the grid's local scale
        there (px per m across and along the floor at the centre column), a separable
        Gaussian over the pixels within 3 std (rounded out, symmetrically). Returns (weights
        float32, (r0, r1, c0, c1)) of the region they cover, or (None, None) if none is seen."""
        h, w = self.xy.shape[:2]
        blobs = []
        for X, Y in spots:
            cc, rc = self.project(X, Y)
            if not (-1.0 <= rc <= h and -w <= cc <= 2 * w):
                continue
            row = min(max(int(rc), 0), h - 1)
            sr, sc = radius * self.rows_per_m[row], radius * self.cols_per_m[row] * X
            if sr <= 0:
                continue
            r0, r1 = max(math.floor(rc - 3 * sr), 0), min(math.ceil(rc + 3 * sr) + 1, h)
            c0, c1 = max(math.floor(cc - 3 * sc), 0), min(math.ceil(cc + 3 * sc) + 1, w)
            if r0 < r1 and c0 < c1:
                blobs.append((rc, cc, sr, sc, r0, r1, c0, c1))
        if not blobs:
            return None, None
        if len(blobs) == 1:
            rc, cc, sr, sc, r0, r1, c0, c1 = blobs[0]
            zr = (self._rows[r0:r1] - np.float32(rc)) * np.float32(1.0 / sr)
            zc = (self._cols[c0:c1] - np.float32(cc)) * np.float32(1.0 / sc)
            return np.outer(np.exp(-0.5 * zr * zr), np.exp(-0.5 * zc * zc)), (r0, r1, c0, c1)
        r0, r1 = min(b[4] for b in blobs), max(b[5] for b in blobs)
        c0, c1 = min(b[6] for b in blobs), max(b[7] for b in blobs)
        wt = np.zeros((r1 - r0, c1 - c0), np.float32)
        for rc, cc, sr, sc, b0, b1, d0, d1 in blobs:
            zr = (self._rows[b0:b1] - np.float32(rc)) * np.float32(1.0 / sr)
            zc = (self._cols[d0:d1] - np.float32(cc)) * np.float32(1.0 / sc)
            wt[b0 - r0:b1 - r0, d0 - c0:d1 - c0] += np.outer(np.exp(-0.5 * zr * zr),
                                                             np.exp(-0.5 * zc * zc))
        return wt, (r0, r1, c0, c1)
