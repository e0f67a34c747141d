"""Structured (dataclass) configs shared by the Hydra apps.

Every YAML file in ``conf/<group>/`` starts from one of the schemas stored here, so a wrong
key or a wrong type fails at start-up with the key's name (Hydra/OmegaConf validation).
Call :func:`register_configs` before ``@hydra.main`` runs (each app module does it at import).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from .schema import section_schema
from .sim.camera import JACKAL_CAMERA, CameraModel
from .sim.scene import SceneConfig


__all__ = ["JackalEnvConfig", "TorcsEnvConfig", "EffectsConfig", "SceneSchema", "CameraSchema",
           "camera_model", "register_configs", "make_env_from_config"]


@dataclass
class EffectsConfig:
    """Per-frame image effects (see :class:`gvfrl.envs.ImageEffects`); defaults: the Jackal's
    (``ImageEffects.jackal()``, docs/simulator.md); 0 switches an effect off."""

    shake: float = 1.0
    brightness_std: float = 0.06
    brightness_drift: float = 0.005
    noise_std: float = 2.0
    exposure_jump_hz: float = 0.05
    exposure_jump_std: float = 0.15
    exposure_tau_s: float = 1.5
    motion_blur_s: float = 0.03
    robot_shadow: float = 0.8
    glare: float = 0.9
    glare_radius: float = 0.05


#: The room around a Jackal road, baked into the floor texture: the fields and defaults of
#: :class:`gvfrl.sim.scene.SceneConfig` (generated from it, so the two cannot drift apart;
#: docs/simulator.md) plus ``enabled`` (false = the plain taped carpet); each group also
#: switches off on its own (``lamps: 0``, ``furniture: 0``, ``seam_depth: 0``, ...).
SceneSchema = section_schema("SceneSchema", SceneConfig, exclude=(), extra=[("enabled", bool, True)],
                             module=__name__, doc="The env's ``scene`` section (see the comment above it).")


#: The Jackal camera's lens and mount (:class:`gvfrl.sim.camera.CameraModel`: focal length f
#: px on the 1920x1080 sensor, division-model k1, mount_height m, pitch rad down, mount_x m ahead
#: of the base's centre, max_range m), generated from it: its defaults are the simulator's
#: (docs/simulator.md, "Camera"). The sensor size is fixed (the appendix's crop is defined on it).
CameraSchema = section_schema("CameraSchema", CameraModel, exclude=("width", "height"), module=__name__,
                              doc="A Jackal ``camera`` section (see the comment above it).")


def camera_model(section) -> CameraModel:
    """The :class:`CameraModel` of a ``camera`` config section (None: the default camera);
    raises ValueError naming the field for a non-physical value."""
    if section is None:
        return JACKAL_CAMERA
    import dataclasses
    kw = {f.name: float(getattr(section, f.name)) for f in dataclasses.fields(CameraModel)
          if f.name not in ("width", "height")}
    for name in ("f", "mount_height", "max_range"):
        if kw[name] <= 0:
            raise ValueError(f"camera.{name} = {kw[name]}: must be > 0")
    if not 0.0 < kw["pitch"] < 1.5:
        raise ValueError(f"camera.pitch = {kw['pitch']}: must lie in (0, 1.5) rad (a downward tilt)")
    return dataclasses.replace(JACKAL_CAMERA, **kw)


@dataclass
class JackalEnvConfig:
    """``gvfrl/JackalLane-v0`` (see :class:`gvfrl.envs.JackalLaneEnv`); lengths m, speeds m/s."""

    id: str = "gvfrl/JackalLane-v0"
    world: str = "jackal"
    road: str = "rectangle_round"
    direction: str = "ccw"
    carpet: Optional[str] = None
    max_speed: float = 0.6
    time_limit: float = 300.0
    start_s: float = 0.0
    start_offset: float = 0.0
    start_heading: float = 0.0
    random_start: bool = False
    actuation_noise: bool = True
    low_dim: bool = False
    supersample: int = 2
    policy_sampling: str = "nearest"  # policy render texture lookup: nearest | linear
    effects: EffectsConfig = field(default_factory=EffectsConfig)
    scene: SceneSchema = field(default_factory=SceneSchema)
    camera: CameraSchema = field(default_factory=CameraSchema)


@dataclass
class TorcsEnvConfig:
    """``gvfrl/TorcsLike-v0`` (see :class:`gvfrl.envs.TorcsLikeEnv`); speeds km/h."""

    id: str = "gvfrl/TorcsLike-v0"
    world: str = "torcs"
    roads: Optional[list] = None  # None = every training track
    test_roads: list = field(default_factory=lambda: [
        "a-speedway", "alpine-2", "dirt-4", "evo-2-r", "spring", "wheel-2"])
    road_sampling: str = "priority"
    max_steps: int = 1200
    max_speed_kmh: float = 100.0
    random_start: bool = False
    actuation_noise: bool = True
    low_dim: bool = False
    supersample: int = 2
    policy_sampling: str = "nearest"  # policy render texture lookup: nearest | linear
    # the Jackal's new conditions (exposure jumps, motion blur, shadow, glare) stay off here
    effects: EffectsConfig = field(default_factory=lambda: EffectsConfig(
        noise_std=1.0, exposure_jump_hz=0.0, exposure_jump_std=0.0, motion_blur_s=0.0,
        robot_shadow=0.0, glare=0.0))


def _effects(cfg) -> Any:
    import dataclasses

    from .envs import ImageEffects
    e = cfg.effects
    return ImageEffects(**{f.name: getattr(e, f.name) for f in dataclasses.fields(ImageEffects)})


def _scene(cfg) -> Any:
    """The env config's scene as a :class:`gvfrl.sim.scene.SceneConfig`, or None if disabled."""
    import dataclasses
    sc = cfg.get("scene") if hasattr(cfg, "get") else getattr(cfg, "scene", None)
    if sc is None or not sc.enabled:
        return None
    kw = {f.name: getattr(sc, f.name) for f in dataclasses.fields(SceneConfig)}
    kw["strip_width"] = tuple(float(v) for v in kw["strip_width"])
    out = SceneConfig(**kw)
    out.validate("env.scene")
    return out


def make_env_from_config(cfg, **overrides):
    """Build the gymnasium env described by an env config (Jackal or TORCS-like)."""
    from .envs import JackalLaneEnv, TorcsLikeEnv
    if cfg.world == "jackal":
        kw = dict(road=cfg.road, direction=cfg.direction, carpet=cfg.carpet,
                  max_speed=cfg.max_speed, time_limit=cfg.time_limit, start_s=cfg.start_s,
                  start_offset=cfg.start_offset, start_heading=cfg.start_heading,
                  random_start=cfg.random_start, effects=_effects(cfg),
                  actuation_noise=cfg.actuation_noise, low_dim=cfg.low_dim,
                  supersample=cfg.supersample, policy_sampling=cfg.policy_sampling,
                  scene=_scene(cfg), camera=camera_model(getattr(cfg, "camera", None)))
        kw.update(overrides)
        return JackalLaneEnv(**kw)
    if cfg.world == "torcs":
        kw = dict(roads=list(cfg.roads) if cfg.roads else None, road_sampling=cfg.road_sampling,
                  max_steps=cfg.max_steps, max_speed_kmh=cfg.max_speed_kmh,
                  random_start=cfg.random_start, effects=_effects(cfg),
                  actuation_noise=cfg.actuation_noise, low_dim=cfg.low_dim,
                  supersample=cfg.supersample, policy_sampling=cfg.policy_sampling)
        kw.update(overrides)
        return TorcsLikeEnv(**kw)
    raise ValueError(f"env.world must be 'jackal' or 'torcs', got {cfg.world!r}")


_REGISTERED = False


def register_configs() -> ConfigStore:
    """Store the schemas under ``<group>/<name>_schema`` (idempotent)."""
    global _REGISTERED
    cs = ConfigStore.instance()
    if not _REGISTERED:
        cs.store(group="env", name="jackal_schema", node=JackalEnvConfig)
        cs.store(group="env", name="torcs_schema", node=TorcsEnvConfig)
        _REGISTERED = True
    return cs


_ = MISSING  # re-exported for schema modules
