"""Target policies tau and proposal distributions eta for counterfactual GVFs.

Two families of action distributions appear in the off-policy GVF method:

* the *target policy* tau(a | s) of the predictions ("what happens if I do this"),
  queried only through its density: ``log_prob(action, tensordict)``;
* the *proposal* eta(a | s) of the behavior discriminator (Algorithm 1, line 16), which
  must be sampled as well: ``sample(shape)`` and ``log_prob(action, tensordict=None)``.

The paper states eta for the Jackal (uniform on [-pi/2, pi/2] rad for steering and on
[0, 1] m/s for target speed, :meth:`UniformBox.jackal`) but not tau. Our default tau is
:class:`LastActionGaussian`: a narrow Gaussian around the action applied at the previous
step (``last_action``, part of the state), i.e. "what happens if I keep doing what I do
now". This is a **choice** (see docs/gvf.md); its standard deviations are constructor
arguments. Densities are over the raw action units (rad, m/s), not truncated to the action
box.

All densities return log-probabilities with the action dimension summed out: an action of
shape ``(*B, d)`` gives a log-density of shape ``(*B,)``.

**A target policy over some action dimensions** (``dims``, ``algo.gvf.tau_dims``): tau may
set only some components of the action and leave the others to the behavior policy,
``tau(a | s) = tau_D(a_D | s) mu(a_rest | s, a_D)``. Then ``rho = tau_D(a_D | s) / mu_D(a_D | s)``
with ``mu_D`` the behavior's marginal over ``D``: the discriminator reads ``a_D`` only
(:class:`gvfrl.modules.networks.BehaviorNetwork`'s ``action_dims``) and tau's and eta's
densities count ``D`` only (the ``dims`` argument of :class:`LastActionGaussian` and
:class:`UniformBox`). Jackal: ``dims = [0]``, "keep steering as now, speed as the data's
driver sets it" (docs/gvf.md, "How much of the data rho uses").
"""

from __future__ import annotations

import math
from typing import Protocol, Sequence, runtime_checkable

import torch
from tensordict import TensorDictBase

__all__ = [
    "TargetPolicy",
    "Proposal",
    "UniformBox",
    "Gaussian",
    "LastActionGaussian",
    "FixedAction",
    "UniformPolicy",
    "JACKAL_STEER_RANGE",
    "JACKAL_ETA_SPEED_RANGE",
    "check_dims",
]

#: Jackal steering range (rad), also the support of the paper's eta for steering.
JACKAL_STEER_RANGE = (-math.pi / 2, math.pi / 2)
#: Support of the paper's eta for the target-speed action (m/s).
JACKAL_ETA_SPEED_RANGE = (0.0, 1.0)

_LOG_2PI = math.log(2.0 * math.pi)


@runtime_checkable
class TargetPolicy(Protocol):
    """A target policy tau, used only through its (log-)density."""

    def log_prob(self, action: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        """Log-density log tau(action | state), summed over the action dimension."""


@runtime_checkable
class Proposal(Protocol):
    """A proposal eta for the behavior discriminator: sampled and evaluated."""

    def sample(self, shape: Sequence[int] | torch.Size) -> torch.Tensor:
        """Draws actions of shape ``(*shape, action_dim)``."""

    def log_prob(
        self, action: torch.Tensor, tensordict: TensorDictBase | None = None
    ) -> torch.Tensor:
        """Log-density log eta(action | state), summed over the action dimension."""


def _as_vector(value, name: str) -> torch.Tensor:
    tensor = torch.as_tensor(value, dtype=torch.float32)
    if tensor.ndim != 1 or tensor.numel() == 0:
        raise ValueError(f"{name} must be a non-empty 1-D sequence, got {value!r}")
    if not torch.isfinite(tensor).all():
        raise ValueError(f"{name} must be finite, got {value!r}")
    return tensor


def _check_action(action: torch.Tensor, dim: int, owner: str) -> None:
    if action.shape[-1:] != (dim,):
        raise ValueError(
            f"{owner}: action must have a trailing dimension of size {dim}, "
            f"got shape {tuple(action.shape)}"
        )


def check_dims(dims, action_dim: int, owner: str) -> list[int] | None:
    """``dims`` (action dimensions a density counts) as a sorted list, or None for all of them.

    Raises ValueError naming ``owner`` unless ``dims`` is non-empty, without repeats, and every
    entry lies in ``range(action_dim)``.
    """
    if dims is None:
        return None
    out = [int(d) for d in dims]
    if not out or len(set(out)) != len(out) or any(d < 0 or d >= action_dim for d in out):
        raise ValueError(f"{owner}: dims must be distinct action indices in 0..{action_dim - 1} "
                         f"(e.g. [0] for the steering alone), got {list(dims)!r}")
    return None if len(out) == action_dim else sorted(out)


def _gaussian_log_prob(action: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    z = (action - mean) / std
    return (-0.5 * z.pow(2) - std.log() - 0.5 * _LOG_2PI).sum(-1)


class UniformBox:
    """Uniform distribution on an axis-aligned box ``[low, high]``.

    Used as the proposal eta (and through :class:`UniformPolicy` as a target policy).
    The log-density is ``-sum(log(high - low))`` inside the box and ``-inf`` outside.

    Args:
        low: lower corner, one value per action dimension (action units).
        high: upper corner, strictly above ``low``.
        dims: the action dimensions the density counts (None: all); samples have every
            dimension. With ``dims`` the density is that of the box's marginal over ``dims``,
            for a discriminator that reads only those (module docstring).
    """

    def __init__(self, low: Sequence[float], high: Sequence[float], dims: Sequence[int] | None = None) -> None:
        self.low = _as_vector(low, "UniformBox.low")
        self.high = _as_vector(high, "UniformBox.high")
        if self.low.shape != self.high.shape:
            raise ValueError(
                f"UniformBox: low {low!r} and high {high!r} must have the same length"
            )
        if not (self.high > self.low).all():
            raise ValueError(f"UniformBox: high {high!r} must exceed low {low!r} everywhere")
        self.dims = check_dims(dims, self.low.numel(), "UniformBox")
        counted = slice(None) if self.dims is None else self.dims
        self._log_volume = float((self.high - self.low)[counted].log().sum())

    @classmethod
    def jackal(cls) -> "UniformBox":
        """The paper's eta for the Jackal: steering U[-pi/2, pi/2] rad, speed U[0, 1] m/s."""
        return cls(
            [JACKAL_STEER_RANGE[0], JACKAL_ETA_SPEED_RANGE[0]],
            [JACKAL_STEER_RANGE[1], JACKAL_ETA_SPEED_RANGE[1]],
        )

    @property
    def action_dim(self) -> int:
        """Number of action dimensions."""
        return self.low.numel()

    def sample(self, shape: Sequence[int] | torch.Size, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draws ``(*shape, action_dim)`` actions uniformly in the box."""
        u = torch.rand((*shape, self.action_dim), generator=generator)
        return self.low + (self.high - self.low) * u

    def log_prob(self, action: torch.Tensor, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """``-log(volume)`` inside the box (boundary included), ``-inf`` outside (both over
        ``dims`` only when given)."""
        _check_action(action, self.action_dim, "UniformBox.log_prob")
        low, high = self.low.to(action), self.high.to(action)
        if self.dims is not None:
            action, low, high = action[..., self.dims], low[self.dims], high[self.dims]
        inside = ((action >= low) & (action <= high)).all(-1)
        out = torch.full(inside.shape, -self._log_volume, dtype=action.dtype, device=action.device)
        return out.masked_fill(~inside, -math.inf)

    def __repr__(self) -> str:
        dims = "" if self.dims is None else f", dims={self.dims}"
        return f"UniformBox(low={self.low.tolist()}, high={self.high.tolist()}{dims})"


class Gaussian:
    """Diagonal Gaussian with a fixed mean and standard deviation (a state-free proposal).

    Args:
        mean: mean per action dimension (action units).
        std: standard deviation per action dimension, > 0.
    """

    def __init__(self, mean: Sequence[float], std: Sequence[float]) -> None:
        self.mean = _as_vector(mean, "Gaussian.mean")
        self.std = _as_vector(std, "Gaussian.std")
        if self.mean.shape != self.std.shape:
            raise ValueError(f"Gaussian: mean {mean!r} and std {std!r} must have the same length")
        if not (self.std > 0).all():
            raise ValueError(f"Gaussian: std must be > 0, got {std!r}")

    @property
    def action_dim(self) -> int:
        """Number of action dimensions."""
        return self.mean.numel()

    def sample(self, shape: Sequence[int] | torch.Size, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draws ``(*shape, action_dim)`` actions."""
        noise = torch.randn((*shape, self.action_dim), generator=generator)
        return self.mean + self.std * noise

    def log_prob(self, action: torch.Tensor, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """Diagonal-Gaussian log-density, summed over the action dimension."""
        _check_action(action, self.action_dim, "Gaussian.log_prob")
        return _gaussian_log_prob(action, self.mean.to(action), self.std.to(action))

    def __repr__(self) -> str:
        return f"Gaussian(mean={self.mean.tolist()}, std={self.std.tolist()})"


class LastActionGaussian:
    """Target policy tau(a | s) = N(a; last_action, diag(std^2)): "keep doing what I do now".

    The paper does not state tau; this is our default **choice** (docs/gvf.md). The
    predictions then answer "where will the lane centre / road angle be if the vehicle keeps
    its current steering and speed", a counterfactual that the behavior data (a random walk
    around the road) covers densely.

    Args:
        std: standard deviation per action dimension (Jackal: rad for steering, m/s for
            target speed). Default ``(0.1, 0.1)``, a choice.
        last_action_key: the tensordict key holding the previous action.
        dims: the action dimensions tau sets (None: all); the density counts only these, and
            the others follow the behavior policy (module docstring). ``std`` still has one
            value per action dimension.
    """

    def __init__(self, std: Sequence[float] = (0.1, 0.1), last_action_key="last_action",
                 dims: Sequence[int] | None = None) -> None:
        self.std = _as_vector(std, "LastActionGaussian.std")
        if not (self.std > 0).all():
            raise ValueError(f"LastActionGaussian: std must be > 0, got {std!r}")
        self.last_action_key = last_action_key
        self.dims = check_dims(dims, self.std.numel(), "LastActionGaussian")

    def log_prob(self, action: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        """log N(action; tensordict[last_action_key], std^2), summed over action dims."""
        _check_action(action, self.std.numel(), "LastActionGaussian.log_prob")
        last = tensordict.get(self.last_action_key, None)
        if last is None:
            raise KeyError(
                f"LastActionGaussian.log_prob: key {self.last_action_key!r} missing from the "
                f"tensordict (keys: {list(tensordict.keys(True, True))})"
            )
        if last.shape != action.shape:
            raise ValueError(
                f"LastActionGaussian.log_prob: {self.last_action_key!r} has shape "
                f"{tuple(last.shape)}, action has shape {tuple(action.shape)}"
            )
        last, std = last.to(action), self.std.to(action)
        if self.dims is not None:
            action, last, std = action[..., self.dims], last[..., self.dims], std[self.dims]
        return _gaussian_log_prob(action, last, std)

    def truth_std(self) -> list[float]:
        """The per-step action noise of a rollout of this tau in the prediction check: ``std``
        on ``dims``, 0 (the last action kept exactly) on the dimensions left to the behavior.
        For the Jackal's random walk, which holds its speed exactly on 88% of the steps and
        otherwise moves it by ~0.02 m/s, a held speed is the check's stand-in for "speed as the
        behavior sets it" (docs/gvf.md)."""
        if self.dims is None:
            return self.std.tolist()
        return [float(s) if i in self.dims else 0.0 for i, s in enumerate(self.std.tolist())]

    def __repr__(self) -> str:
        dims = "" if self.dims is None else f", dims={self.dims}"
        return f"LastActionGaussian(std={self.std.tolist()}, last_action_key={self.last_action_key!r}{dims})"


class FixedAction:
    """Target policy concentrated on one fixed action: N(a; action, diag(std^2)).

    A Dirac target has no density with respect to continuous behavior data, so the fixed
    action is smoothed by a narrow Gaussian.

    Args:
        action: the fixed action (e.g. ``(0.0, 0.3)``: straight ahead at 0.3 m/s).
        std: standard deviation per action dimension, > 0.
    """

    def __init__(self, action: Sequence[float], std: Sequence[float] = (0.1, 0.1)) -> None:
        self._gaussian = Gaussian(action, std)

    def log_prob(self, action: torch.Tensor, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """Log-density of the smoothed fixed action."""
        return self._gaussian.log_prob(action)

    def __repr__(self) -> str:
        return f"FixedAction(action={self._gaussian.mean.tolist()}, std={self._gaussian.std.tolist()})"


class UniformPolicy:
    """Target policy uniform on a box (state-independent).

    Args:
        low, high: box corners (action units); see :class:`UniformBox`.
    """

    def __init__(self, low: Sequence[float], high: Sequence[float]) -> None:
        self._box = UniformBox(low, high)

    def log_prob(self, action: torch.Tensor, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """``-log(volume)`` inside the box, ``-inf`` outside."""
        return self._box.log_prob(action)

    def __repr__(self) -> str:
        return f"UniformPolicy(low={self._box.low.tolist()}, high={self._box.high.tolist()})"
