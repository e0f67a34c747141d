"""World definition files (``envs/<world>/<road>.yaml``) and the worlds built from them.

One YAML file per road; adding a road means adding a file. A file is validated strictly: an
unknown key, fewer than 3 control points, a lane width <= 0, a road that crosses itself
without ``crossing: true`` (or declares it and does not), all raise :class:`WorldFileError`
naming the file and the field.

Schema (keys marked * are required)::

    name*: rectangle                  # must match the file name
    world*: jackal | torcs
    split*: train | train_extra | validation | test
                                      # validation: for choices, never trained or reported on;
                                      # train_extra: training roads beyond the paper's six
                                      # (generated: gvfrl.sim.road_gen), used only when named
    shape*: circle | spline | polygon # polygon: straight segments, sharp or rounded corners
    control_points: [[x, y], ...]     # m, spline/polygon; >= 3
    center: [x, y]                    # m, circle
    radius: 1.5                       # m, circle
    corner_radius: 0.0                # m, polygon (0 = sharp corners)
    scale: 1.0                        # multiplies every coordinate
    lane_width*: 0.76                 # m (between the inner edges of the markings)
    crossing: false                   # the centerline crosses itself (figure-8)
    surface*: carpet_a                # see gvfrl.sim.surfaces
    roadside: grass                   # torcs: what lies beyond the road edge
    marking:
      line_width: 0.05                # m
      brightness: 235                 # gray level of the tape / paint
      dashed_center: false
      gaps: 0.0                       # fraction of the markings missing (damage)
      fade: 0.0                       # fraction of the markings faded (damage)
      distractors: 0                  # extra stray marks near the road (damage)
      curbs: false                    # red/white kerbs on the outside of bends (torcs)
    base: rectangle_round             # a damaged variant names the road it damages
    description: free text
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
import tempfile
import time
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from .road import (
    Road,
    circle_centerline,
    polygon_centerline,
    self_intersections,
    spline_centerline,
)
from .surfaces import Surface, get_surface

__all__ = [
    "WorldFileError",
    "MarkingSpec",
    "RoadSpec",
    "World",
    "ENVS_DIR",
    "WORLD_SCALES",
    "load_road_spec",
    "list_roads",
    "load_world",
    "TEXTURE_BUILDER_VERSION",
    "texture_cache_dir",
    "texture_cache_key",
    "cached_texture",
]

ENVS_DIR = Path(__file__).resolve().parents[2] / "envs"


class WorldFileError(ValueError):
    """A world definition file is invalid; the message names the file and the field."""


@dataclass(frozen=True)
class WorldScale:
    """Per-world constants: centerline spacing and texture resolution (m, m/px)."""

    spacing: float
    texture_res: float
    margin: float
    color: bool


WORLD_SCALES = {
    "jackal": WorldScale(spacing=0.01, texture_res=0.005, margin=2.5, color=True),
    "torcs": WorldScale(spacing=0.5, texture_res=0.25, margin=60.0, color=False),
}


@dataclass(frozen=True)
class MarkingSpec:
    line_width: float = 0.05
    brightness: int = 235
    dashed_center: bool = False
    gaps: float = 0.0
    fade: float = 0.0
    distractors: int = 0
    curbs: bool = False


@dataclass(frozen=True)
class RoadSpec:
    name: str
    world: str
    split: str
    shape: str
    lane_width: float
    surface: str
    path: str = ""
    control_points: tuple = ()
    center: tuple = (0.0, 0.0)
    radius: float = 0.0
    corner_radius: float = 0.0
    scale: float = 1.0
    crossing: bool = False
    roadside: str = ""
    marking: MarkingSpec = field(default_factory=MarkingSpec)
    base: str = ""
    description: str = ""

    @property
    def damaged(self) -> bool:
        m = self.marking
        return m.gaps > 0 or m.fade > 0 or m.distractors > 0


#: the splits a world file may declare: training (the paper's roads, the default), extra training
#: roads (collected on only when named), validation (choices are made on it), test
SPLITS = ("train", "train_extra", "validation", "test")
_REQUIRED = {"name", "world", "split", "shape", "lane_width", "surface"}
_TOP_KEYS = set(RoadSpec.__dataclass_fields__) - {"path"}
_MARK_KEYS = set(MarkingSpec.__dataclass_fields__)


def _err(path, fld, msg) -> WorldFileError:
    return WorldFileError(f"{path}: field '{fld}': {msg}")


def _number(path, fld, v, positive=False, lo=None, hi=None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(path, fld, f"expected a number, got {v!r}")
    v = float(v)
    if positive and v <= 0:
        raise _err(path, fld, f"must be > 0, got {v}")
    if lo is not None and v < lo or hi is not None and v > hi:
        raise _err(path, fld, f"must be in [{lo}, {hi}], got {v}")
    return v


def load_road_spec(path) -> RoadSpec:
    """Parse and validate one world definition file."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise WorldFileError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(raw, dict):
        raise WorldFileError(f"{path}: expected a mapping at the top level")
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise _err(path, sorted(unknown)[0], f"unknown key (allowed: {sorted(_TOP_KEYS)})")
    missing = _REQUIRED - set(raw)
    if missing:
        raise _err(path, sorted(missing)[0], "missing required key")
    if raw["name"] != path.stem:
        raise _err(path, "name", f"{raw['name']!r} must match the file name {path.stem!r}")
    if raw["world"] not in WORLD_SCALES:
        raise _err(path, "world", f"{raw['world']!r} not one of {sorted(WORLD_SCALES)}")
    if raw["split"] not in SPLITS:
        raise _err(path, "split", f"{raw['split']!r} not one of {sorted(SPLITS)}")
    if raw["shape"] not in ("circle", "spline", "polygon"):
        raise _err(path, "shape", f"{raw['shape']!r} not one of ['circle', 'polygon', 'spline']")
    kw = dict(raw)
    kw["lane_width"] = _number(path, "lane_width", raw["lane_width"], positive=True)
    for fld in ("surface", "roadside"):
        if raw.get(fld):
            try:
                get_surface(raw[fld])
            except ValueError as e:
                raise _err(path, fld, str(e).split(": ", 1)[1]) from None
    if raw["shape"] == "circle":
        kw["radius"] = _number(path, "radius", raw.get("radius"), positive=True)
        c = raw.get("center", [0.0, 0.0])
        if not (isinstance(c, (list, tuple)) and len(c) == 2):
            raise _err(path, "center", f"expected [x, y], got {c!r}")
        kw["center"] = tuple(float(x) for x in c)
    else:
        cp = raw.get("control_points")
        if not isinstance(cp, list) or len(cp) < 3:
            n = len(cp) if isinstance(cp, list) else 0
            raise _err(path, "control_points", f"need at least 3 points [x, y], got {n}")
        for i, p in enumerate(cp):
            if not (isinstance(p, (list, tuple)) and len(p) == 2):
                raise _err(path, f"control_points[{i}]", f"expected [x, y], got {p!r}")
        kw["control_points"] = tuple(tuple(float(x) for x in p) for p in cp)
    if "corner_radius" in raw:
        kw["corner_radius"] = _number(path, "corner_radius", raw["corner_radius"], lo=0.0)
    if "scale" in raw:
        kw["scale"] = _number(path, "scale", raw["scale"], positive=True)
    mk = raw.get("marking") or {}
    if not isinstance(mk, dict):
        raise _err(path, "marking", "expected a mapping")
    bad = set(mk) - _MARK_KEYS
    if bad:
        raise _err(path, f"marking.{sorted(bad)[0]}", f"unknown key (allowed: {sorted(_MARK_KEYS)})")
    for k in ("gaps", "fade"):
        if k in mk:
            mk[k] = _number(path, f"marking.{k}", mk[k], lo=0.0, hi=0.9)
    if "line_width" in mk:
        mk["line_width"] = _number(path, "marking.line_width", mk["line_width"], positive=True)
    kw["marking"] = MarkingSpec(**mk)
    kw["path"] = str(path)
    spec = RoadSpec(**kw)
    _check_crossing(spec)
    return spec


def _check_crossing(spec: RoadSpec) -> None:
    pts = centerline(spec)
    n_cross = self_intersections(pts, stride=max(1, len(pts) // 400))
    if n_cross and not spec.crossing:
        raise _err(spec.path, "crossing", f"the road crosses itself {n_cross} time(s): "
                   "declare 'crossing: true' (queries then use the window search)")
    if spec.crossing and not n_cross:
        raise _err(spec.path, "crossing", "declared true but the road never crosses itself")


def centerline(spec: RoadSpec) -> np.ndarray:
    """The spec's centerline (m), counter-clockwise or as given, resampled by arc length."""
    sp = WORLD_SCALES[spec.world].spacing
    if spec.shape == "circle":
        pts = circle_centerline(np.array(spec.center) * spec.scale, spec.radius * spec.scale, sp)
    elif spec.shape == "spline":
        pts = spline_centerline(np.array(spec.control_points) * spec.scale, sp)
    else:
        pts = polygon_centerline(np.array(spec.control_points) * spec.scale,
                                 spec.corner_radius * spec.scale, sp)
    return pts


def list_roads(world: str, split: str | None = None, envs_dir=None) -> list[str]:
    """Names of the roads defined for ``world`` (optionally only one split), sorted."""
    d = Path(envs_dir or ENVS_DIR) / world
    if not d.is_dir():
        raise FileNotFoundError(f"no world folder {d}")
    names = []
    for p in sorted(d.glob("*.yaml")):
        if split is None or load_road_spec(p).split == split:
            names.append(p.stem)
    return names


# ----------------------------------------------------------------------------------------------
# The world: road + top-down texture
# ----------------------------------------------------------------------------------------------
class World:
    """A road and the top-down texture of its surroundings, as the camera sees them.

    The texture maps world (x, y) to pixel (col, row) by
    ``col = (x - x0) / res - 0.5`` and ``row = (y1 - y) / res - 0.5``.

    Attributes:
        spec: the RoadSpec; road: Road in the counter-clockwise (file) order;
        texture: (H, W, 3) BGR uint8 (Jackal) or None; gray: (H, W) uint8;
        x0, y1: texture origin (m); res: m per texel; surface: the floor's Surface;
        scene: the per-frame lighting of a dressed world (:class:`gvfrl.sim.scene.Scene`,
        set by :func:`gvfrl.sim.scene.dress_world`) or None.
    """

    def __init__(self, spec: RoadSpec, road: Road, texture, gray, x0: float, y1: float,
                 res: float, scene=None):
        self.spec = spec
        self.road = road
        self.texture = texture
        self.gray = gray
        self.x0, self.y1, self.res = float(x0), float(y1), float(res)
        self.surface: Surface = get_surface(spec.surface)
        self.scene = scene

    @property
    def name(self) -> str:
        return self.spec.name

    def mirrored(self) -> "World":
        """The mirror image about the x axis (y -> -y): texture flipped, road mirrored."""
        h = self.gray.shape[0]
        y0 = self.y1 - h * self.res
        tex = None if self.texture is None else np.ascontiguousarray(self.texture[::-1])
        return World(self.spec, self.road.mirrored(), tex,
                     np.ascontiguousarray(self.gray[::-1]), self.x0, -y0, self.res,
                     None if self.scene is None else self.scene.mirrored())


def _seed(*parts) -> int:
    return zlib.crc32("/".join(map(str, parts)).encode())


def _pattern(rng, shape, surf: Surface, res: float) -> np.ndarray:
    """Coarse smooth noise plus fine speckle, zero mean, float32 gray levels."""
    h, w = shape
    step = max(surf.grain / res, 1.0)
    ch, cw = max(int(h / step) + 2, 2), max(int(w / step) + 2, 2)
    coarse = rng.standard_normal((ch, cw)).astype(np.float32)
    coarse = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC) * surf.noise
    fine = rng.standard_normal((h, w)).astype(np.float32) * surf.fine_noise
    fine = cv2.GaussianBlur(fine, (0, 0), 1.0)
    return coarse + fine


def _to_px(world_xy, x0, y1, res):
    col = (world_xy[:, 0] - x0) / res - 0.5
    row = (y1 - world_xy[:, 1]) / res - 0.5
    return np.stack([col, row], axis=1)


def _polylines(img, pts_px, color, thickness, mask_segments=None, closed=True):
    """Draw a polyline with sub-pixel precision (shift 4), optionally only some segments."""
    shift = 4
    p = np.round(pts_px * (1 << shift)).astype(np.int32)
    th = max(int(round(thickness)), 1)
    if mask_segments is None:
        cv2.polylines(img, [p], closed, color, th, cv2.LINE_AA, shift)
        return
    n = len(p)
    # draw runs of consecutive kept segments
    keep = np.asarray(mask_segments, bool)
    start = None
    for i in range(n + 1):
        k = keep[i % n] if i < n else False
        if k and start is None:
            start = i
        if not k and start is not None:
            idx = np.arange(start, i + 1) % n
            cv2.polylines(img, [p[idx]], False, color, th, cv2.LINE_AA, shift)
            start = None


def _run_mask(rng, n: int, fraction: float, run_len: int) -> np.ndarray:
    """Boolean mask over n segments with about ``fraction`` of them True, in runs."""
    mask = np.zeros(n, bool)
    if fraction <= 0:
        return mask
    n_runs = max(1, int(round(fraction * n / run_len)))
    for s in rng.integers(0, n, size=n_runs):
        mask[np.arange(s, s + run_len) % n] = True
    return mask


def build_texture(spec: RoadSpec, road: Road):
    """Paint the top-down texture of a world (deterministic: seeded by the road's name)."""
    sc = WORLD_SCALES[spec.world]
    res = sc.texture_res
    lo = road.points.min(0) - sc.margin
    hi = road.points.max(0) + sc.margin
    w = int(math.ceil((hi[0] - lo[0]) / res))
    h = int(math.ceil((hi[1] - lo[1]) / res))
    x0, y1 = lo[0], hi[1]
    rng = np.random.default_rng(_seed(spec.world, spec.base or spec.name))
    floor = get_surface(spec.surface)
    m = spec.marking
    lw_px = m.line_width / res
    if spec.world == "jackal":
        img = np.empty((h, w, 3), np.float32)
        pat = _pattern(rng, (h, w), floor, res)
        for c in range(3):
            img[..., c] = floor.color[c] + pat * (0.8 + 0.2 * c)
        img = np.clip(img, 0, 255).astype(np.uint8)
        tape = (m.brightness, m.brightness, m.brightness)
        half = road.half_width + m.line_width / 2  # lane width is between the tapes' inner edges
        drng = np.random.default_rng(_seed(spec.world, spec.name, "damage"))
        for side in (+1, -1):
            edge = _to_px(road.offset_curve(side * half), x0, y1, res)
            n = len(edge)
            run = max(int(0.25 / sc.spacing), 2)
            gaps = _run_mask(drng, n, m.gaps, run)
            fade = _run_mask(drng, n, m.fade, run) & ~gaps
            _polylines(img, edge, tape, lw_px, mask_segments=~gaps & ~fade)
            if fade.any():
                faded = tuple(int(0.45 * b + 0.55 * f) for b, f in zip(tape, floor.color))
                _polylines(img, edge, faded, lw_px * 0.7, mask_segments=fade)
        for _ in range(m.distractors):
            # stray tape strips near the lane, at random angles
            s0 = drng.uniform(0, road.length)
            p, hd = road.point_at(s0)
            off = drng.choice([-1, 1]) * drng.uniform(0.45, 0.9)
            c = p + off * np.array([-math.sin(hd), math.cos(hd)])
            ang = hd + drng.uniform(-1.2, 1.2)
            ln = drng.uniform(0.2, 0.5)
            seg = np.stack([c - 0.5 * ln * np.array([math.cos(ang), math.sin(ang)]),
                            c + 0.5 * ln * np.array([math.cos(ang), math.sin(ang)])])
            _polylines(img, _to_px(seg, x0, y1, res), tape, lw_px, closed=False)
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        return (img if sc.color else None), gray, x0, y1, res
    # TORCS-like: gray world of roadside, road surface, edge lines, kerbs
    roadside = get_surface(spec.roadside or "grass")
    gray = np.float32(np.mean(roadside.color)) + _pattern(rng, (h, w), roadside, res)
    road_mask = np.zeros((h, w), np.uint8)
    _polylines(road_mask, _to_px(road.points, x0, y1, res), 255, 2 * road.half_width / res)
    surf_img = np.float32(np.mean(floor.color)) + _pattern(rng, (h, w), floor, res)
    alpha = road_mask.astype(np.float32) / 255.0
    gray = gray * (1 - alpha) + surf_img * alpha
    gray = np.clip(gray, 0, 255).astype(np.uint8)
    paint = int(m.brightness)
    if m.curbs:
        curv = road.curvature()
        for side in (+1, -1):
            outside = (curv * side) < -0.004  # outside of a bend on this side
            edge = _to_px(road.offset_curve(side * (road.half_width + 0.6)), x0, y1, res)
            stripes = (np.arange(len(edge)) // 4) % 2 == 0
            _polylines(gray, edge, 200, 1.2 / res, mask_segments=outside & stripes)
            _polylines(gray, edge, 80, 1.2 / res, mask_segments=outside & ~stripes)
    drng = np.random.default_rng(_seed(spec.world, spec.name, "damage"))
    for side in (+1, -1):
        edge = _to_px(road.offset_curve(side * (road.half_width - m.line_width)), x0, y1, res)
        gaps = _run_mask(drng, len(edge), m.gaps, 20)
        _polylines(gray, edge, paint, lw_px, mask_segments=~gaps)
    if m.dashed_center:
        ctr = _to_px(road.points, x0, y1, res)
        dashes = (np.arange(len(ctr)) // 6) % 2 == 0
        _polylines(gray, ctr, paint, lw_px, mask_segments=dashes)
    return None, gray, x0, y1, res


# ----------------------------------------------------------------------------------------------
# On-disk cache of built textures
# ----------------------------------------------------------------------------------------------
TEXTURE_BUILDER_VERSION = 1  # bump when build_texture paints differently
CACHE_DIR_ENV = "GVFRL_CACHE_DIR"  # "off" disables the disk cache
_STALE_TMP_S = 3600.0  # s: a temp file this old was left by a killed writer
_UNUSED_ENTRY_S = 86400.0  # s: another key's entry of a road unused this long is removed


def texture_cache_dir() -> Path | None:
    """The folder of cached textures: ``$GVFRL_CACHE_DIR/textures``, by default
    ``$XDG_CACHE_HOME/gvfrl/textures`` (``~/.cache/gvfrl/textures``); None if
    ``GVFRL_CACHE_DIR=off``. Read at each call, so tests can point it elsewhere."""
    root = os.environ.get(CACHE_DIR_ENV, "")
    if root.strip().lower() == "off":
        return None
    if not root:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gvfrl"
    return Path(root).expanduser() / "textures"


@functools.cache
def _builder_digest() -> str:
    """Hash of the code that paints a texture (this module and the road geometry), so that
    an edit of the builder invalidates the cache even if TEXTURE_BUILDER_VERSION was not
    bumped, plus the numpy and OpenCV versions (their RNG and drawing)."""
    from . import road as road_module
    h = hashlib.sha256(f"{TEXTURE_BUILDER_VERSION}|{np.__version__}|{cv2.__version__}".encode())
    for mod_file in (__file__, road_module.__file__):
        try:
            h.update(Path(mod_file).read_bytes())
        except OSError:  # no source (a frozen install): the version alone keys the builder
            pass
    return h.hexdigest()


def texture_cache_key(spec: RoadSpec, road: Road) -> str:
    """Hex key of a texture: the world file's content, the parsed spec (with a replaced
    surface), the surfaces' looks, the world scale, the road's centerline and the builder
    (version and code). Any change to one of them gives a new key."""
    h = hashlib.sha256(_builder_digest().encode())
    h.update(Path(spec.path).read_bytes() if spec.path else b"")
    h.update(repr(dataclasses.replace(spec, path="")).encode())
    h.update(repr(get_surface(spec.surface)).encode())
    h.update(repr(get_surface(spec.roadside or "grass")).encode())
    h.update(repr(WORLD_SCALES[spec.world]).encode())
    h.update(np.ascontiguousarray(road.points, np.float64).tobytes())
    h.update(repr(float(road.half_width)).encode())
    return h.hexdigest()[:32]


def _entry_stem(spec: RoadSpec) -> str:
    return f"{spec.world}-{spec.name}@{spec.surface}"


def _read_entry(path: Path, key: str):
    """The texture tuple stored at ``path``, or None if it is missing or unusable (truncated,
    corrupt: the zip's CRC-32 is checked on reading, wrong key, inconsistent arrays)."""
    try:
        f = open(path, "rb")
    except OSError:  # no entry (or no folder): a miss
        return None
    try:
        with f, np.load(f, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            gray = z["gray"]
            texture = z["texture"] if "texture" in z.files else None
            x0, y1, res = (float(v) for v in z["origin"])
    except Exception as e:  # noqa: BLE001 - any unreadable entry is rebuilt, never fatal
        warnings.warn(f"texture cache: unreadable entry {path} ({type(e).__name__}: {e}); "
                      "rebuilding it", RuntimeWarning, stacklevel=3)
        return None
    ok = gray.dtype == np.uint8 and gray.ndim == 2 and np.isfinite([x0, y1, res]).all()
    if texture is not None:
        ok = ok and texture.dtype == np.uint8 and texture.shape == gray.shape + (3,)
    if not ok:
        warnings.warn(f"texture cache: inconsistent entry {path}; rebuilding it",
                      RuntimeWarning, stacklevel=3)
        return None
    try:
        os.utime(path)  # last use: what the removal of unused entries goes by
    except OSError:
        pass
    return texture, gray, x0, y1, res


def _write_entry(folder: Path, path: Path, key: str, built) -> None:
    """Store ``built`` at ``path`` atomically (a temp file in the same folder, then
    ``os.replace``: readers and concurrent writers see a whole entry or none), then remove
    this road's entries of other keys unused for a day (an edited world file; checkouts of
    other builder versions sharing the folder keep theirs while they use them) and temp
    files left by killed writers. A failure (read-only or full disk) only warns."""
    texture, gray, x0, y1, res = built
    arrays = {"key": np.array(key), "gray": gray, "origin": np.array([x0, y1, res], np.float64)}
    if texture is not None:
        arrays["texture"] = texture
    tmp = None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
        tmp = None
    except OSError as e:
        warnings.warn(f"texture cache: cannot write {path} ({e}); continuing without it",
                      RuntimeWarning, stacklevel=3)
        return
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
    stem = path.name.rsplit("-", 1)[0]
    now = time.time()
    for other in folder.iterdir():
        name = other.name
        try:
            if (name.endswith(".npz") and name.rsplit("-", 1)[0] == stem and other != path
                    and now - other.stat().st_mtime > _UNUSED_ENTRY_S):
                other.unlink()
            elif (name.startswith(f".{stem}-") and name.endswith(".tmp")
                  and now - other.stat().st_mtime > _STALE_TMP_S):
                other.unlink()
        except OSError:
            pass  # another process removed it first


def cached_texture(spec: RoadSpec, road: Road):
    """:func:`build_texture`'s result, read from the disk cache (:func:`texture_cache_dir`)
    when an entry of the same :func:`texture_cache_key` is there, else built and stored.
    An unreadable entry is rebuilt and replaced."""
    folder = texture_cache_dir()
    if folder is None:
        return build_texture(spec, road)
    key = texture_cache_key(spec, road)
    path = folder / f"{_entry_stem(spec)}-{key}.npz"
    hit = _read_entry(path, key)
    if hit is not None:
        return hit
    built = build_texture(spec, road)
    _write_entry(folder, path, key, built)
    return built


_WORLDS_IN_MEMORY = 16  # the 15 TORCS-like tracks, or the Jackal roads on both carpets


@functools.lru_cache(maxsize=_WORLDS_IN_MEMORY)
def _load_world_cached(world: str, name: str, envs_dir: str, surface: str | None) -> World:
    path = Path(envs_dir) / world / f"{name}.yaml"
    if not path.exists():
        known = list_roads(world, envs_dir=envs_dir)
        raise FileNotFoundError(f"no road {name!r} in {path.parent} (known: {known})")
    spec = load_road_spec(path)
    if spec.world != world:
        raise _err(path, "world", f"{spec.world!r} but the file lies in {world!r}")
    if surface is not None and surface != spec.surface:
        get_surface(surface, f"load_world({world!r}, {name!r})")
        spec = dataclasses.replace(spec, surface=surface)
    road = Road(centerline(spec), spec.lane_width / 2, spec.name, spec.crossing)
    texture, gray, x0, y1, res = cached_texture(spec, road)
    return World(spec, road, texture, gray, x0, y1, res)


def load_world(world: str = "jackal", name: str = "circle", surface: str | None = None,
               envs_dir=None) -> World:
    """Load (and cache) the world ``envs/<world>/<name>.yaml`` with its texture.

    The last 16 worlds stay in memory (an env visiting each of the nine training tracks
    shares them with the other envs of the process); textures are also kept on disk
    (:func:`cached_texture`), so a new process builds each texture only once.

    ``surface`` replaces the file's floor (e.g. a training road laid on the test carpet).
    """
    return _load_world_cached(world, name, str(Path(envs_dir or ENVS_DIR).resolve()), surface)
