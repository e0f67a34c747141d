"""N gymnasium road envs stepped in one process as one batched TorchRL env.

The camera simulator takes about 0.1 ms a step, so stepping several copies in the training
process costs little, while it lets the policy (a convolutional network) run on a batch
of N observations instead of N batches of one, and replaces N passes through TorchRL's
``GymWrapper`` by one. Processes (``ParallelEnv``) would add inter-process copies and
start-up for work that is cheaper than the copies on a 2-core machine
(bench/bench_ddpg.py measures both).

:class:`BatchedGymEnv` is a plain :class:`torchrl.envs.EnvBase` of batch size ``[N]``:

* observation keys: the entries of the gymnasium ``Dict`` observation space (``Box``
  spaces only), shapes ``(N, *shape)`` and the spaces' dtypes;
* ``action`` (N, action_dim) float32, bounded by the action space;
* ``reward`` (N, 1) float32; ``done``, ``terminated``, ``truncated`` (N, 1) bool;
* partial resets through TorchRL's ``_reset`` mask (the collector resets only the envs
  that finished; the others keep their state);
* ``set_seed(seed)`` resets env ``i`` with ``seed + i`` at once (as ``GymWrapper`` does
  with ``seed`` for one env, so ``N = 1`` reproduces a ``GymWrapper`` run exactly).

The gymnasium envs stay reachable as :attr:`BatchedGymEnv.envs` (checkpoints pickle them).
"""

from __future__ import annotations

from typing import Callable, Sequence

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

__all__ = ["BatchedGymEnv"]


def _box_spec(name: str, space, n: int):
    if not isinstance(space, gym.spaces.Box):
        raise TypeError(f"BatchedGymEnv: observation {name!r} is a {type(space).__name__}; only Box spaces are supported")
    dtype = torch.from_numpy(np.zeros((), space.dtype)).dtype
    shape = (n, *space.shape)
    if np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)):
        low = torch.as_tensor(np.broadcast_to(space.low, space.shape).copy()).expand(shape)
        high = torch.as_tensor(np.broadcast_to(space.high, space.shape).copy()).expand(shape)
        return Bounded(low.to(dtype), high.to(dtype), shape, dtype=dtype)
    return Unbounded(shape, dtype=dtype)


class BatchedGymEnv(EnvBase):
    """``N`` gymnasium envs with ``Dict`` observations as one TorchRL env (see module doc).

    Args:
        envs: the gymnasium envs, or zero-argument callables that build them; all must share
            the observation and action spaces of the first.
    """

    def __init__(self, envs: Sequence[gym.Env | Callable[[], gym.Env]]) -> None:
        built = [e() if callable(e) and not isinstance(e, gym.Env) else e for e in envs]
        if not built:
            raise ValueError("BatchedGymEnv: needs at least one env")
        n = len(built)
        super().__init__(batch_size=torch.Size([n]), device="cpu")
        self.envs: list[gym.Env] = built
        obs_space = built[0].observation_space
        if not isinstance(obs_space, gym.spaces.Dict):
            raise TypeError(f"BatchedGymEnv: observation space must be a Dict, got {type(obs_space).__name__}")
        for i, e in enumerate(built[1:], 1):
            if e.observation_space != obs_space or e.action_space != built[0].action_space:
                raise ValueError(f"BatchedGymEnv: env {i} has other observation/action spaces than env 0")
        self._obs_keys = list(obs_space.spaces)
        self._obs_dtypes = {k: obs_space[k].dtype for k in self._obs_keys}
        self._obs_shapes = {k: obs_space[k].shape for k in self._obs_keys}
        self.observation_spec = Composite(
            {k: _box_spec(k, obs_space[k], n) for k in self._obs_keys}, shape=(n,))
        act = built[0].action_space
        self.action_spec = _box_spec("action", act, n)
        self.reward_spec = Unbounded((n, 1), dtype=torch.float32)
        self.done_spec = Composite(
            {k: Categorical(2, (n, 1), dtype=torch.bool) for k in ("done", "terminated", "truncated")}, shape=(n,))
        self._last_obs: list[dict | None] = [None] * n

    @property
    def num_envs(self) -> int:
        """Number of gymnasium envs."""
        return len(self.envs)

    # ------------------------------------------------------------ helpers
    def _stack(self, obs: list[dict]) -> dict[str, torch.Tensor]:
        out = {}
        for k in self._obs_keys:
            buf = np.empty((len(obs), *self._obs_shapes[k]), self._obs_dtypes[k])
            for i, o in enumerate(obs):
                buf[i] = o[k]
            out[k] = torch.from_numpy(buf)
        return out

    def _flags(self, values) -> torch.Tensor:
        return torch.from_numpy(np.asarray(values, dtype=bool).reshape(-1, 1))

    # ------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
        which = range(self.num_envs) if mask is None else mask.reshape(-1).nonzero().reshape(-1).tolist()
        for i in which:
            self._last_obs[i], _ = self.envs[i].reset()
        false = self._flags([False] * self.num_envs)
        return TensorDict({**self._stack(self._last_obs), "done": false, "terminated": false.clone(),
                           "truncated": false.clone()}, batch_size=self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").detach().cpu().numpy()
        rewards = np.empty((self.num_envs, 1), np.float32)
        term, trunc = [], []
        for i, env in enumerate(self.envs):
            obs, r, te, tr, _ = env.step(actions[i])
            self._last_obs[i] = obs
            rewards[i, 0] = r
            term.append(te)
            trunc.append(tr)
        terminated, truncated = self._flags(term), self._flags(trunc)
        return TensorDict({**self._stack(self._last_obs), "reward": torch.from_numpy(rewards),
                           "done": terminated | truncated, "terminated": terminated, "truncated": truncated},
                          batch_size=self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        for i, env in enumerate(self.envs):
            self._last_obs[i], _ = env.reset(seed=None if seed is None else int(seed) + i)

    def close(self, *, raise_if_closed: bool = True) -> None:  # noqa: D401 - EnvBase API
        """Closes the gymnasium envs."""
        for env in self.envs:
            env.close()
        super().close(raise_if_closed=raise_if_closed)
