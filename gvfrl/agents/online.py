"""Online pieces of the TORCS-like agents: environment, psi module, exploration, evaluation.

* :func:`make_online_env`: ``TransformedEnv(GymWrapper(CumulantObservation(TorcsLikeEnv)),
  InitTracker())``; with ``num_envs=N``, ``N`` such gymnasium envs stepped in the training
  process as one batched env (:class:`gvfrl.envs.BatchedGymEnv`, batch size ``[N]``). The cumulants [alpha, beta] of ``info`` are exposed as the ``cumulant``
  entry (so TorchRL stores ``("next", "cumulant")`` = c_{t+1} of Algorithm 1, line 6); no
  policy reads it. The DDPG-LowDim baseline instead gets [alpha, beta] as the observation
  ``lowdim`` (``low_dim=True``), available to it at test time too.
* :class:`PsiModule`: phi = predictor(s) without gradient, psi = [phi, last_action,
  speed / max_speed] (docs/conventions.md, speed normalized: docs/ddpg.md).
* :func:`make_ou_exploration`: TorchRL's ``OrnsteinUhlenbeckProcessModule`` with the paper's
  theta = 1.0, sigma = 0.1, dt = 0.01 and no annealing. Its update is Euler-Maruyama,
  x' = x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1), whose stationary standard deviation is
  sigma sqrt(dt / (1 - (1 - theta dt)^2)) = sigma / sqrt(theta (2 - theta dt))
  (:func:`ou_stationary_std`; the continuous process has sigma / sqrt(2 theta)).
The evaluation episodes on the test tracks are :func:`gvfrl.evaluation.torcs.evaluate`.
"""

from __future__ import annotations

import math
from typing import Sequence

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl.data import Bounded
from torchrl.envs import GymWrapper, InitTracker, TransformedEnv
from torchrl.modules import OrnsteinUhlenbeckProcessModule

from ..config import make_env_from_config
from ..envs.batched import BatchedGymEnv
from .ddpg_networks import psi_from_phi

__all__ = [
    "CumulantObservation",
    "make_online_env",
    "PsiModule",
    "make_ou_exploration",
    "UnbatchedPolicy",
    "ou_stationary_std",
]



class CumulantObservation(gym.Wrapper):
    """Adds ``cumulant`` = [info[name] for name in names] (float32) to the observation dict.

    Args:
        env: a Dict-observation gymnasium env whose ``info`` carries the cumulant fields.
        names: the info fields (default alpha, beta).
    """

    def __init__(self, env: gym.Env, names: Sequence[str] = ("alpha", "beta")) -> None:
        super().__init__(env)
        self.names = tuple(names)
        spaces = dict(env.observation_space.spaces)
        spaces["cumulant"] = gym.spaces.Box(-np.inf, np.inf, (len(self.names),), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    def _add(self, obs: dict, info: dict) -> dict:
        missing = [n for n in self.names if n not in info]
        if missing:
            raise KeyError(f"CumulantObservation: info has no field(s) {missing} (fields: {sorted(info)})")
        obs = dict(obs)
        obs["cumulant"] = np.array([info[n] for n in self.names], np.float32)
        return obs

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._add(obs, info), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._add(obs, info), reward, terminated, truncated, info


def make_online_env(env_cfg, *, cumulants: Sequence[str] = ("alpha", "beta"), low_dim: bool = False,
                    seed: int | None = None, num_envs: int | None = None, **overrides) -> TransformedEnv:
    """The training environment as a TorchRL env (+ InitTracker for the OU noise).

    Args:
        env_cfg: a :class:`gvfrl.config.TorcsEnvConfig` (training tracks, eq. 15 sampling).
        cumulants: info fields of the ``cumulant`` entry.
        low_dim: add the ``lowdim`` = [alpha, beta] observation (DDPG-LowDim).
        seed: seed of the env's RNG (track choice, noise); env ``i`` of a batch gets
            ``seed + i``.
        num_envs: None: one env through TorchRL's ``GymWrapper`` (unbatched); ``N >= 1``:
            :class:`gvfrl.envs.BatchedGymEnv` of ``N`` envs (batch size ``[N]``), each
            sampling its own training tracks.
        overrides: keyword arguments for :class:`gvfrl.envs.TorcsLikeEnv`.
    """
    if env_cfg.world != "torcs":
        raise ValueError(f"make_online_env: env.world must be 'torcs' for the DDPG agents, got {env_cfg.world!r}")

    def make_one():
        return CumulantObservation(make_env_from_config(env_cfg, low_dim=low_dim, **overrides), cumulants)

    if num_envs is None:
        base = GymWrapper(make_one())
    else:
        if int(num_envs) < 1:
            raise ValueError(f"make_online_env: num_envs must be >= 1, got {num_envs}")
        base = BatchedGymEnv([make_one() for _ in range(int(num_envs))])
    env = TransformedEnv(base, InitTracker())
    if seed is not None:
        env.set_seed(int(seed))
    return env


def unwrapped_envs(env: TransformedEnv) -> list:
    """The :class:`~gvfrl.envs.TorcsLikeEnv` (one per batch entry) inside a :func:`make_online_env` env."""
    base = env.base_env
    if isinstance(base, BatchedGymEnv):
        return [e.unwrapped for e in base.envs]
    return [base._env.unwrapped]


class PsiModule(TensorDictModuleBase):
    """Writes ``phi`` = predictor(s) (no gradient) and ``psi`` = [phi, last_action, speed * scale].

    Args:
        predictor: the GVF predictor (a TensorDictModule writing ``phi``).
        speed_scale: 1 / max_speed_kmh.
    """

    def __init__(self, predictor, speed_scale: float) -> None:
        super().__init__()
        self.predictor = predictor
        self.speed_scale = float(speed_scale)
        self.in_keys = list(dict.fromkeys(predictor.in_keys))
        self.out_keys = ["phi", "psi"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Adds phi and psi to ``tensordict``."""
        with torch.no_grad():
            self.predictor(tensordict)
        phi = tensordict.get("phi")
        tensordict.set("psi", psi_from_phi(phi, tensordict.get("last_action"), tensordict.get("speed"), self.speed_scale))
        return tensordict


class UnbatchedPolicy(TensorDictModuleBase):
    """Runs ``module`` on a batch of one when the input has no batch dimension.

    The TorchRL wrapper of a single gymnasium env yields unbatched tensordicts
    (``pixels`` (1, H, W)); the image encoders need (*B, 1, H, W).

    Args:
        module: a TensorDictModule(-like) with ``in_keys`` and ``out_keys``.
        device (optional): the module's device; inputs elsewhere (CPU observations of an
            evaluation episode) are moved there and the outputs moved back.
    """

    def __init__(self, module, device=None) -> None:
        super().__init__()
        self.module = module
        self.device = None if device is None else torch.device(device)
        self.in_keys = list(module.in_keys)
        self.out_keys = list(module.out_keys)

    def _elsewhere(self, tensordict: TensorDictBase) -> bool:
        if self.device is None:
            return False
        first = tensordict.get(self.in_keys[0])
        return first.device != self.device

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the module's outputs into ``tensordict``."""
        moved = self._elsewhere(tensordict)
        if tensordict.batch_dims > 0 and not moved:
            return self.module(tensordict)
        sub = tensordict.select(*self.in_keys)
        if tensordict.batch_dims == 0:
            sub = sub.unsqueeze(0)
        source = tensordict.get(self.in_keys[0]).device
        sub = self.module(sub.to(self.device).contiguous() if moved else sub.contiguous())
        for key in self.out_keys:
            value = sub.get(key)
            value = value[0] if tensordict.batch_dims == 0 else value
            tensordict.set(key, value.to(source) if moved else value)
        return tensordict


def make_ou_exploration(action_spec, *, theta: float = 1.0, sigma: float = 0.1, dt: float = 0.01) -> OrnsteinUhlenbeckProcessModule:
    """OU noise added to the actor's action, clipped to the action box (no annealing).

    ``eps`` stays 1 (eps_init = eps_end = 1) and sigma stays constant (no sigma_min): the
    paper anneals nothing. ``safe=True`` projects the noisy action back onto ``action_spec``.
    """
    if not isinstance(action_spec, Bounded):
        action_spec = Bounded(-torch.ones(2), torch.ones(2), (2,))
    return OrnsteinUhlenbeckProcessModule(spec=action_spec, eps_init=1.0, eps_end=1.0, annealing_num_steps=1,
                                          theta=theta, sigma=sigma, dt=dt, mu=0.0, safe=True)


def ou_stationary_std(theta: float, sigma: float, dt: float) -> float:
    """Stationary std of the Euler-Maruyama OU recursion used by TorchRL (see module doc)."""
    a = 1.0 - theta * dt
    if abs(a) >= 1.0:
        raise ValueError(f"ou_stationary_std: |1 - theta dt| = {abs(a)} >= 1, the recursion has no stationary law")
    return sigma * math.sqrt(dt / (1.0 - a * a))
