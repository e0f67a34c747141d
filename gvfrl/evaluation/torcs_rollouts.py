"""Rollouts of a noisy driver on TORCS-like tracks, as rows for the readability instrument.

The online agents learn from what their exploring actor drives; before that actor can drive,
what it sees is a few metres of road before a crash. To ask whether the GVF targets can be
*read* from the TORCS-like images (issue 27, section 1), :func:`record_rollouts` drives
:class:`gvfrl.sim.controllers.CarRandomWalk` (pure pursuit of a wandering lateral offset,
noisy steering and speed) on each track and keeps what the GVF-DDPG predictor reads:
``pixels`` (1, 64, 128) uint8, ``speed`` km/h, ``last_action`` and the labels alpha, beta of
the same state. An episode starts at a random point of the track and ends when the car
leaves the road or after ``episode_steps``; each episode is one segment (``bag_id``) of the
returned :class:`gvfrl.evaluation.readability.ReadabilityData`, whose return targets run
to the segment's end (a crash ends the return, as the env's termination ends the GVF's).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from .readability import ReadabilityData, readability_targets

__all__ = ["DriverConfig", "make_driver", "record_rollouts", "track_rows", "drive"]


@dataclass
class DriverConfig:
    """The noisy driver of the rollouts (:class:`gvfrl.sim.controllers.CarRandomWalk`).

    Attributes:
        lookahead: pure-pursuit look-ahead (m).
        offset_std, offset_max, offset_tau: the wandering target offset, units of the half
            lane width H (alpha's), its clip and its correlation time (s).
        steer_noise, steer_tau: OU steering noise, stationary std (steer units) and time (s).
        speed_cmd_low, speed_cmd_high, speed_hold: the speed command's range ([-1, 1] maps to
            [0.5, 1] x max speed) and mean hold time (s).
        episode_steps: the longest episode (10 Hz steps) before a restart elsewhere.
    """

    lookahead: float = 15.0
    offset_std: float = 0.4
    offset_max: float = 0.8
    offset_tau: float = 3.0
    steer_noise: float = 0.1
    steer_tau: float = 0.5
    speed_cmd_low: float = -1.0
    speed_cmd_high: float = 0.6
    speed_hold: float = 5.0
    episode_steps: int = 1200


def make_driver(env, cfg: DriverConfig, rng: np.random.Generator):
    """The noisy driver of ``cfg`` for the track of ``env`` (a TorcsLikeEnv after reset)."""
    from ..sim.controllers import CarRandomWalk
    return CarRandomWalk(env.sim.road.points, env.sim.road.half_width, rng, lookahead=cfg.lookahead,
                         offset_std=cfg.offset_std, offset_max=cfg.offset_max, offset_tau=cfg.offset_tau,
                         steer_noise=cfg.steer_noise, steer_tau=cfg.steer_tau,
                         speed_cmd_range=(cfg.speed_cmd_low, cfg.speed_cmd_high), speed_hold=cfg.speed_hold)


def track_rows(env_cfg, road: str, frames: int, driver: DriverConfig, seed: int) -> dict:
    """``frames`` rows of the driver on one track (:func:`drive` on a fresh env)."""
    from ..config import make_env_from_config
    env = make_env_from_config(env_cfg, roads=[road], road_sampling="cycle", random_start=True,
                               max_steps=int(driver.episode_steps))
    try:
        rng = np.random.default_rng(seed)
        return drive(env, make_driver(env, driver, rng), frames, seed, road)
    finally:
        env.close()


def drive(env, ctrl, frames: int, seed: int, road: str) -> dict:
    """Rows of ``ctrl`` driving ``env`` (restarted on ``road`` after each episode): arrays
    pixels, speed, last_action (the observation), alpha, beta (``info`` of the *same* state),
    done (True on an episode's last row, and on the last row), episode (0, 1, ...)."""
    rows = {k: [] for k in ("pixels", "speed", "last_action", "alpha", "beta", "done", "episode")}
    episode = 0
    obs, info = env.reset(seed=seed, options={"road": road})
    ctrl.reset()
    while len(rows["alpha"]) < frames:
        rows["pixels"].append(np.asarray(obs["pixels"], np.uint8))
        rows["speed"].append(float(np.asarray(obs["speed"]).reshape(-1)[0]))
        rows["last_action"].append(np.asarray(obs["last_action"], np.float32))
        rows["alpha"].append(float(info["alpha"]))
        rows["beta"].append(float(info["beta"]))
        rows["episode"].append(episode)
        x, y, yaw = info["pose"]
        obs, _, terminated, truncated, info = env.step(ctrl.act(x, y, yaw))
        end = bool(terminated or truncated)
        rows["done"].append(end or len(rows["alpha"]) == frames)
        if end and len(rows["alpha"]) < frames:
            episode += 1
            obs, info = env.reset(options={"road": road})
            ctrl.reset()
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["pixels"] = np.stack(rows["pixels"]).astype(np.uint8)
    return out


def record_rollouts(env_cfg, roads: Sequence[str], frames_per_road: int, gammas: Sequence[float], *,
                    driver: DriverConfig | None = None, seed: int = 0, scale: bool = True, tol: float = 1e-3,
                    progress: bool = False) -> ReadabilityData:
    """Rollouts of the driver on every track of ``roads`` (``frames_per_road`` rows each) as
    :class:`ReadabilityData` (speed in km/h with ``speed_scale = 1 / env.max_speed_kmh``, the
    GVF-DDPG predictor's normalisation; segments = episodes, numbered across tracks).

    Track ``k`` is driven with seed ``seed + k`` (its own draws, whatever the other tracks).
    """
    from tqdm.auto import tqdm
    driver = driver or DriverConfig()
    if frames_per_road < 1:
        raise ValueError(f"record_rollouts: frames_per_road must be >= 1, got {frames_per_road}")
    parts, offset = [], 0
    for k, road in enumerate(tqdm(list(roads), desc="rollouts", disable=not progress, leave=False)):
        part = track_rows(env_cfg, road, int(frames_per_road), driver, seed + k)
        part["bag_id"] = part.pop("episode") + offset
        offset = int(part["bag_id"].max()) + 1
        part["road"] = np.full(len(part["alpha"]), road, dtype=object)
        parts.append(part)
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    targets, valid, _ = readability_targets(cat["alpha"], cat["beta"], cat["done"], gammas, scale=scale, tol=tol)
    return ReadabilityData(pixels=torch.from_numpy(cat["pixels"]),
                           speed=torch.from_numpy(cat["speed"].astype(np.float32)).reshape(-1, 1),
                           last_action=torch.from_numpy(cat["last_action"].astype(np.float32)),
                           targets=torch.from_numpy(targets), valid=torch.from_numpy(valid),
                           road=cat["road"], bag_id=cat["bag_id"].astype(np.int64),
                           speed_scale=1.0 / float(env_cfg.max_speed_kmh))
