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

__all__ = ["JackalEnvConfig", "TorcsEnvConfig", "EffectsConfig", "register_configs",
           "make_env_from_config"]


@dataclass
class EffectsConfig:
    """Image effects (see :class:`gvfrl.envs.ImageEffects`)."""

    shake: float = 1.0
    brightness_std: float = 0.06
    brightness_drift: float = 0.005
    noise_std: float = 2.0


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
    effects: EffectsConfig = field(default_factory=lambda: EffectsConfig(noise_std=1.0))


def _effects(cfg) -> Any:
    from .envs import ImageEffects
    e = cfg.effects
    return ImageEffects(shake=e.shake, brightness_std=e.brightness_std,
                        brightness_drift=e.brightness_drift, noise_std=e.noise_std)


def make_env_from_config(cfg, **overrides):
    """Build the gymnasium env described by an env config (Jackal or TORCS-like)."""
    from .envs import JackalLaneEnv, TorcsLikeEnv
    if cfg.world == "jackal":
        kw = dict(road=cfg.road, direction=cfg.direction, carpet=cfg.carpet,
                  max_speed=cfg.max_speed, time_limit=cfg.time_limit, start_s=cfg.start_s,
                  start_offset=cfg.start_offset, start_heading=cfg.start_heading,
                  random_start=cfg.random_start, effects=_effects(cfg),
                  actuation_noise=cfg.actuation_noise, low_dim=cfg.low_dim,
                  supersample=cfg.supersample, policy_sampling=cfg.policy_sampling)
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
