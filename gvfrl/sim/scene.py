"""The room around a Jackal road: lighting, carpet strips and seams, furniture and clutter.

The appendix's E2E-BCQ failed at "learning end to end from 40 h of diverse real images"; a
taped lane on a plain carpet is far easier than that room. :func:`dress_world` bakes the
static part of the room into a world's top-down texture once (so it costs nothing per frame):

* an illumination field: ambient light, a window's directional light with the soft shadows
  of the furniture beside the road, and pools of light under ceiling lamps;
* carpet strips (rolls laid side by side) of slightly different brightness, tint and pile
  shading, with dark seams between them (the tape covers the seams);
* clutter at and beyond the lane edges: furniture legs, boxes, cables.

The per-frame part (the robot's own shadow from the window light, the specular glare of the
lamps on the tape, which moves with the camera) lives in
:class:`gvfrl.envs.camera_sim.CameraSim` and reads the :class:`Scene` stored on the world.

Everything is seeded by the road's name (a damaged variant shares its base road's room), so a
road always shows the same room; training and test roads show different rooms. The world is
flat: a box or a table leg appears as its footprint on the floor (what the camera sees of it
from 0.32 m is mostly its base), a choice. Lengths m, angles rad.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .worlds import World, _polylines, _seed, _to_px

__all__ = ["SceneConfig", "Scene", "dress_world", "specular_point"]

_COARSE = 0.02  # m per cell of the smooth fields (illumination), upsampled to the texture
_GLOSSY = 160  # unlit gray level above which a texel is tape (carpets stay below ~140)


@dataclass(frozen=True)
class SceneConfig:
    """What the room around a road looks like. Each group has its own switch (0 = off).

    Lighting (multiplies the texture; 1 = the texture as built):
        ambient: light from everywhere; window: the window's directional light on top of it
        (the furniture and the robot shadow this part); window_elevation: its elevation (rad);
        lamps: number of ceiling lamps; pool_gain, pool_radius: a lamp's pool of light (added
        light at its centre, Gaussian std in m); lamp_height: m above the floor (glare).
    Carpet:
        strip_width: (min, max) width of the carpet strips (m); strip_contrast: std of a strip's
        brightness factor; strip_tint: std of its per-channel tint; pile_shading: brightness
        change across a strip (peak to peak, fraction); seam_depth: darkening at a seam
        (fraction); seam_width: its Gaussian half width (m).
    Furniture and clutter (placed outside the lane and its tape):
        furniture: tables/shelves (4 legs, a soft shadow cast by the window light);
        furniture_height: m (sets the shadow's displacement); shadow_blur: penumbra std (m);
        boxes, cables: clutter objects near the road.
    """

    ambient: float = 0.62
    window: float = 0.3
    window_elevation: float = 0.55
    lamps: int = 6
    pool_gain: float = 0.45
    pool_radius: float = 0.8
    lamp_height: float = 2.6
    strip_width: tuple = (0.9, 1.8)
    strip_contrast: float = 0.06
    strip_tint: float = 0.03
    pile_shading: float = 0.08
    seam_depth: float = 0.35
    seam_width: float = 0.006
    furniture: int = 4
    furniture_height: float = 0.72
    shadow_blur: float = 0.06
    boxes: int = 5
    cables: int = 4

    @classmethod
    def none(cls) -> "SceneConfig":
        """A plain, uniformly lit floor: the texture as built."""
        return cls(ambient=1.0, window=0.0, lamps=0, strip_contrast=0.0, strip_tint=0.0,
                   pile_shading=0.0, seam_depth=0.0, furniture=0, boxes=0, cables=0)

    def validate(self, where: str = "scene") -> None:
        """Raise a ValueError naming the field for a value out of range."""
        for name in ("ambient", "window", "pool_gain", "strip_contrast", "strip_tint",
                     "pile_shading", "seam_depth"):
            if getattr(self, name) < 0:
                raise ValueError(f"{where}.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("lamps", "furniture", "boxes", "cables"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ValueError(f"{where}.{name} must be a count >= 0, got {v}")
        for name in ("pool_radius", "lamp_height", "seam_width", "furniture_height",
                     "shadow_blur"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{where}.{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.window_elevation <= math.pi / 2:
            raise ValueError(f"{where}.window_elevation must be in (0, pi/2] rad, "
                             f"got {self.window_elevation}")
        lo, hi = self.strip_width
        if not 0 < lo <= hi:
            raise ValueError(f"{where}.strip_width must be (min, max) with 0 < min <= max m, "
                             f"got {self.strip_width}")
        if self.seam_depth > 1 or self.ambient + self.window <= 0:
            raise ValueError(f"{where}: need seam_depth <= 1 and ambient + window > 0")


@dataclass(frozen=True)
class Scene:
    """The per-frame part of a dressed world's lighting (world frame).

    window_azimuth: direction towards the window light (rad); window_share: the fraction of
    the unshadowed light it gives (what the robot's shadow removes); window_elevation: rad;
    lamps: (N, 2) lamp positions (m); lamp_height: m; glossy: (H, W) bool over the texture,
    the texels that can shine (tape, packing tape), as the world's texture is laid out.
    """

    window_azimuth: float
    window_share: float
    window_elevation: float
    lamps: tuple
    lamp_height: float
    glossy: np.ndarray = dataclasses.field(default=None, compare=False, repr=False)

    def mirrored(self) -> "Scene":
        """The mirror image about the x axis (y -> -y)."""
        glossy = None if self.glossy is None else np.ascontiguousarray(self.glossy[::-1])
        return dataclasses.replace(self, window_azimuth=-self.window_azimuth,
                                   lamps=tuple((x, -y) for x, y in self.lamps), glossy=glossy)


def specular_point(camera_xy, camera_height: float, lamp_xy, lamp_height: float) -> np.ndarray:
    """Where a lamp's mirror image is seen on the floor from the camera (m): the floor point
    between the two ground projections at ``h_c / (h_c + h_L)`` of the way to the lamp (the
    angles of incidence and reflection are equal)."""
    c, lamp = np.asarray(camera_xy, float), np.asarray(lamp_xy, float)
    return c + (lamp - c) * (camera_height / (camera_height + lamp_height))


# ----------------------------------------------------------------------------------------------
# texture coordinates and placement
# ----------------------------------------------------------------------------------------------
def _texel_xy(world: World, res: float, shape) -> tuple[np.ndarray, np.ndarray]:
    """World x of each column and y of each row of a grid of cell size ``res`` over the
    texture (cell centres)."""
    h, w = shape
    xs = world.x0 + (np.arange(w) + 0.5) * res
    ys = world.y1 - (np.arange(h) + 0.5) * res
    return xs.astype(np.float32), ys.astype(np.float32)


def _extent(world: World) -> tuple[float, float, float, float]:
    h, w = world.gray.shape
    return world.x0, world.x0 + w * world.res, world.y1 - h * world.res, world.y1


def _clear_of_lane(world: World, pts: np.ndarray, clearance: float) -> bool:
    """All ``pts`` (m) lie at least ``clearance`` m beyond the outer edge of the tape."""
    lw = world.spec.marking.line_width
    d, _ = world.road._tree.query(pts)
    return bool((d >= world.road.half_width + lw + clearance).all())


def _beside_road(world: World, rng, near: float, far: float) -> tuple[np.ndarray, float]:
    """A point ``near``..``far`` m beyond the lane centre's edge, left or right, and the road
    heading there."""
    p, hd = world.road.point_at(float(rng.uniform(0, world.road.length)))
    off = rng.choice([-1.0, 1.0]) * (world.road.half_width + rng.uniform(near, far))
    return p + off * np.array([-math.sin(hd), math.cos(hd)]), hd


def _rect(center, size, angle) -> np.ndarray:
    """Corners (4, 2) of a rectangle (m)."""
    c, s = math.cos(angle), math.sin(angle)
    hx, hy = size[0] / 2, size[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return np.asarray(center) + local @ np.array([[c, s], [-s, c]])


def _densify(poly: np.ndarray, step: float = 0.02) -> np.ndarray:
    """Points along a closed polygon's edges every ``step`` m (for the clearance check)."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, 0)):
        n = max(int(np.hypot(*(b - a)) / step), 1)
        out.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    return np.concatenate(out)


def _place(world, rng, size_fn, near, far, clearance, tries=60):
    """A rectangle beside the road clear of the lane, or None."""
    for _ in range(tries):
        size = size_fn()
        c, hd = _beside_road(world, rng, near + max(size) / 2, far + max(size) / 2)
        poly = _rect(c, size, hd + rng.uniform(-0.4, 0.4))
        if _clear_of_lane(world, _densify(poly), clearance):
            return poly
    return None


# ----------------------------------------------------------------------------------------------
# the fields
# ----------------------------------------------------------------------------------------------
def _layout(world: World, cfg: SceneConfig) -> dict:
    """Every random choice of the room, drawn from the road's own seed."""
    spec = world.spec
    rng = np.random.default_rng(_seed("scene", spec.world, spec.base or spec.name))
    xa, xb, ya, yb = _extent(world)
    lay = {"window_azimuth": float(rng.uniform(-math.pi, math.pi))}
    lay["lamps"] = [(float(rng.uniform(xa + 0.5, xb - 0.5)),
                     float(rng.uniform(ya + 0.5, yb - 0.5))) for _ in range(cfg.lamps)]
    lay["strip_angle"] = float(rng.uniform(0, math.pi))
    lo, hi = cfg.strip_width
    span = math.hypot(xb - xa, yb - ya)
    edges = [-span / 2 - rng.uniform(0, hi)]
    while edges[-1] < span / 2:
        edges.append(edges[-1] + rng.uniform(lo, hi))
    n = len(edges) - 1
    lay["strip_edges"] = np.array(edges, np.float32)
    lay["strip_gain"] = 1.0 + cfg.strip_contrast * rng.standard_normal(n)
    lay["strip_tint"] = 1.0 + cfg.strip_tint * rng.standard_normal((n, 3))
    lay["strip_pile"] = cfg.pile_shading * rng.choice([-1.0, 1.0], n)
    tables = []
    for _ in range(cfg.furniture):
        poly = _place(world, rng, lambda: (rng.uniform(0.5, 1.2), rng.uniform(0.4, 0.8)),
                      0.15, 0.9, 0.1)
        if poly is not None:
            tables.append(poly)
    lay["tables"] = tables
    boxes = []
    for _ in range(cfg.boxes):
        poly = _place(world, rng, lambda: (rng.uniform(0.15, 0.45), rng.uniform(0.15, 0.4)),
                      0.05, 0.6, 0.03)
        if poly is not None:
            boxes.append((poly, float(rng.uniform(0.7, 1.1))))
    lay["boxes"] = boxes
    cables = []
    for _ in range(cfg.cables):
        for _ in range(60):  # a smooth wiggly cable, from the tape's outer edge outwards
            c, hd = _beside_road(world, rng, 0.06, 0.5)
            ang = hd + rng.uniform(-math.pi, math.pi)
            n_pts = 40
            turn = np.cumsum(rng.normal(0, 0.12, n_pts))
            step = rng.uniform(0.6, 1.8) / n_pts
            pts = c + np.cumsum(step * np.stack([np.cos(ang + turn), np.sin(ang + turn)], 1), 0)
            if _clear_of_lane(world, pts, 0.0):
                cables.append(pts)
                break
    lay["cables"] = cables
    return lay


def _illumination(world: World, cfg: SceneConfig, lay: dict) -> np.ndarray:
    """(h, w) float32 light level over the texture: ambient + window x (1 - furniture shadow)
    + lamp pools, computed on a coarse grid and upsampled (the field is smooth)."""
    h, w = world.gray.shape
    k = max(int(round(_COARSE / world.res)), 1)
    ch, cw = -(-h // k), -(-w // k)
    xs, ys = _texel_xy(world, world.res * k, (ch, cw))
    light = np.full((ch, cw), cfg.ambient, np.float32)
    if cfg.window > 0:
        shadow = np.zeros((ch, cw), np.float32)
        az = lay["window_azimuth"]
        d = -cfg.furniture_height / math.tan(cfg.window_elevation) * np.array(
            [math.cos(az), math.sin(az)])  # the table top's shadow, away from the window
        for poly in lay["tables"]:
            px = _to_px(poly + d, world.x0, world.y1, world.res * k)
            cv2.fillPoly(shadow, [np.round(px * 16).astype(np.int32)], 1.0, cv2.LINE_AA, 4)
        sig = cfg.shadow_blur / (world.res * k)
        shadow = cv2.GaussianBlur(shadow, (0, 0), sig)
        light += cfg.window * (1.0 - shadow)
    for lx, ly in lay["lamps"]:
        gx = np.exp(-((xs - lx) ** 2) / (2 * cfg.pool_radius ** 2))
        gy = np.exp(-((ys - ly) ** 2) / (2 * cfg.pool_radius ** 2))
        light += cfg.pool_gain * np.outer(gy, gx).astype(np.float32)
    return cv2.resize(light, (w, h), interpolation=cv2.INTER_LINEAR)


def _carpet(world: World, cfg: SceneConfig, lay: dict) -> np.ndarray | None:
    """(h, w, 3) float32 factor of the carpet strips: strip brightness x tint x pile shading
    x seam darkening; None when all of these are off."""
    if not (cfg.strip_contrast or cfg.strip_tint or cfg.pile_shading or cfg.seam_depth):
        return None
    h, w = world.gray.shape
    xs, ys = _texel_xy(world, world.res, (h, w))
    cx0 = 0.5 * (xs[0] + xs[-1])
    cy0 = 0.5 * (ys[0] + ys[-1])
    a = lay["strip_angle"]
    u = ((ys[:, None] - cy0) * np.float32(math.sin(a))
         + (xs[None, :] - cx0) * np.float32(math.cos(a)))
    edges = lay["strip_edges"]
    idx = np.clip(np.searchsorted(edges, u) - 1, 0, len(edges) - 2)
    left, width = edges[idx], (edges[idx + 1] - edges[idx])
    t = (u - left) / width  # 0..1 across the strip
    f = lay["strip_gain"].astype(np.float32)[idx] * (
        1.0 + lay["strip_pile"].astype(np.float32)[idx] * (t - 0.5))
    if cfg.seam_depth:
        dist = np.minimum(u - left, left + width - u)
        f *= 1.0 - cfg.seam_depth * np.exp(-(dist / cfg.seam_width) ** 2)
    return f[..., None] * lay["strip_tint"].astype(np.float32)[idx]


def _draw_clutter(img: np.ndarray, world: World, lay: dict) -> None:
    """Furniture legs, boxes and cables drawn into a float32 BGR texture (in place)."""
    x0, y1, res = world.x0, world.y1, world.res
    for poly in lay["tables"]:
        for corner, inward in zip(poly, poly.mean(0) - poly):
            leg = corner + 0.06 * inward / np.linalg.norm(inward)
            sq = _rect(leg, (0.045, 0.045), 0.0)
            cv2.fillPoly(img, [np.round(_to_px(sq, x0, y1, res) * 16).astype(np.int32)],
                         (38, 36, 34), cv2.LINE_AA, 4)
    for poly, shade in lay["boxes"]:
        px = np.round(_to_px(poly, x0, y1, res) * 16).astype(np.int32)
        cv2.fillPoly(img, [px], tuple(shade * c for c in (70, 125, 170)), cv2.LINE_AA, 4)
        cv2.polylines(img, [px], True, tuple(0.6 * shade * c for c in (70, 125, 170)),
                      max(int(0.015 / res), 1), cv2.LINE_AA, 4)
        mid = 0.5 * (poly[0] + poly[1]), 0.5 * (poly[2] + poly[3])  # packing tape across
        _polylines(img, _to_px(np.array(mid), x0, y1, res), (150, 170, 185), 0.04 / res,
                   closed=False)
    for pts in lay["cables"]:
        _polylines(img, _to_px(pts, x0, y1, res), (25, 25, 28), 0.009 / res, closed=False)


@functools.lru_cache(maxsize=8)
def dress_world(world: World, cfg: SceneConfig = SceneConfig()) -> World:
    """The world with the room of ``cfg`` baked into its texture (Jackal worlds only; cached).

    The returned World shares the road and carries ``scene`` (:class:`Scene`) for the
    per-frame effects; its texture and gray image are new arrays.
    """
    if world.texture is None:
        raise ValueError(f"dress_world: {world.name!r} has no colour texture (a Jackal world "
                         "is needed; the TORCS-like worlds are not dressed)")
    cfg.validate()
    lay = _layout(world, cfg)
    img = world.texture.astype(np.float32)
    carpet = _carpet(world, cfg, lay)
    if carpet is not None:
        # the tape lies on top of the carpet (and hides its seams): the carpet factor fades
        # out over the bright tape texels
        tape = np.clip((world.gray.astype(np.float32) - 140.0) / 80.0, 0.0, 1.0)[..., None]
        img *= 1.0 + (carpet - 1.0) * (1.0 - tape)
    _draw_clutter(img, world, lay)
    # what can shine: tape and packing tape (bright before the lighting; the carpet is not)
    glossy = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_BGR2GRAY) > _GLOSSY
    img *= _illumination(world, cfg, lay)[..., None]
    tex = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    gray = cv2.cvtColor(tex, cv2.COLOR_BGR2GRAY)
    total = cfg.ambient + cfg.window
    scene = Scene(window_azimuth=lay["window_azimuth"], window_share=cfg.window / total,
                  window_elevation=cfg.window_elevation, lamps=tuple(lay["lamps"]),
                  lamp_height=cfg.lamp_height, glossy=glossy)
    return World(world.spec, world.road, tex, gray, world.x0, world.y1, world.res, scene=scene)
