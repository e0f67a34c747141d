"""Evaluation episodes of the online (TORCS-like) agents on the test tracks.

:func:`evaluate`: one deterministic episode per test track (no exploration noise, no
actuation noise, fixed seed) and its metrics (:data:`EVAL_METRICS`): episode length, mean
|alpha|, mean |beta|, std of the change in target-speed command (jerkiness, Fig. 27), return,
mean speed (km/h), and the alpha trace (Fig. 28).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase

from ..config import make_env_from_config

__all__ = ["evaluate", "EVAL_METRICS"]

EVAL_METRICS = ("episode_length", "mean_abs_alpha", "mean_abs_beta", "speed_jerk_std", "return", "mean_speed_kmh")


def _obs_td(obs: dict) -> dict:
    out = {}
    for k, v in obs.items():
        t = torch.from_numpy(np.asarray(v))
        out[k] = t.unsqueeze(0)
    return out


@torch.no_grad()
def evaluate(policy: Callable[[TensorDictBase], TensorDictBase], env_cfg, roads: Sequence[str], *,
             max_steps: int = 300, seed: int = 0, low_dim: bool = False, envs: dict | None = None,
             keep_traces: bool = False) -> dict:
    """One deterministic episode per track; returns ``{road: {metric: value, ("trace": ...)}}``.

    Args:
        policy: reads a batch-1 TensorDict of the observation and writes ``action``
            (the actor, with psi for GVF-DDPG, without exploration noise).
        env_cfg: the env config (its noise settings; actuation noise is turned off).
        roads: test tracks.
        max_steps: episode length limit (10 Hz steps).
        seed: reset seed of every episode (same image noise every evaluation).
        envs: a cache ``{road: env}`` reused between evaluations (filled when given).
        keep_traces: also return ``alpha`` and ``speed_cmd`` traces (Fig. 28).

    Metrics: see :data:`EVAL_METRICS` (speed in km/h, alpha/beta dimensionless/rad).
    """
    from tensordict import TensorDict
    results = {}
    for road in roads:
        env = envs.get(road) if envs is not None else None
        if env is None:
            env = make_env_from_config(env_cfg, roads=[road], road_sampling="cycle", max_steps=max_steps,
                                       actuation_noise=False, low_dim=low_dim)
            if envs is not None:
                envs[road] = env
        obs, info = env.reset(seed=seed, options={"road": road})
        alphas, betas, cmds, speeds, ret = [], [], [], [], 0.0
        for _ in range(max_steps):
            td = TensorDict(_obs_td(obs), batch_size=[1])
            action = policy(td).get("action")[0].clamp(-1.0, 1.0).numpy()
            obs, reward, terminated, truncated, info = env.step(action)
            alphas.append(info["alpha"])
            betas.append(info["beta"])
            speeds.append(info["speedX"])
            cmds.append(float(action[1]))
            ret += reward
            if terminated or truncated:
                break
        dc = np.diff(np.asarray(cmds)) if len(cmds) > 1 else np.zeros(1)
        res = {
            "episode_length": float(len(alphas)),
            "mean_abs_alpha": float(np.mean(np.abs(alphas))),
            "mean_abs_beta": float(np.mean(np.abs(betas))),
            "speed_jerk_std": float(np.std(dc)),
            "return": float(ret),
            "mean_speed_kmh": float(np.mean(speeds)),
        }
        if keep_traces:
            res["trace"] = {"alpha": np.asarray(alphas, np.float32), "speed_cmd": np.asarray(cmds, np.float32)}
        results[road] = res
    return results
