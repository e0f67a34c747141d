"""Importance ratio rho = tau / mu_hat computed when a transition enters a replay buffer.

Algorithm 1/2, lines 8-10: with the behavior discriminator g(a, s) (trained by
:class:`gvfrl.objectives.BehaviorLoss`),

    mu_hat(a|s) = g / (1 - g) * eta(a|s),      rho = tau(a|s) / mu_hat(a|s)
                = tau(a|s) * (1 - g) / (g * eta(a|s)).

With the logit l of g (g = sigmoid(l)), (1 - g) / g = exp(-l), so the ratio is computed in
log space as ``rho = exp(log tau - l - log eta)``. g is kept inside [g_min, 1 - g_min] by
clamping the logit (a choice, default g_min = 1e-3), and rho is clipped to ``rho_range``
(a choice, default [0, 100]).

:class:`ImportanceRatio` is a TorchRL :class:`~torchrl.envs.transforms.Transform` meant to
run at *write* time: append it to a replay buffer with ``invert=True``
(``rb.append_transform(ImportanceRatio(...), invert=True)``); extending the buffer then calls
its forward, which writes ``rho``; sampling leaves the data unchanged. With a
``TensorDictReplayBuffer(..., priority_key="rho", sampler=PrioritizedSampler(capacity,
alpha=1.0, beta=0.0))`` the stored rho is the sampling priority, so minibatches are drawn
with probability rho_i / sum_j rho_j (Algorithm 1, line 12).

The discriminator is *not* registered as a submodule: ``append_transform`` calls ``.eval()``
on the transform, and that must not switch the network that the behavior optimizer is
training. During the computation the discriminator is put in eval mode (no dropout, frozen
normalization statistics) and its previous mode is restored afterwards.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl.envs.transforms import Transform

__all__ = ["ImportanceRatio", "buffer_rho_bar", "rho_ess"]


class ImportanceRatio(Transform):
    """Write-time transform storing rho = tau(a|s) (1 - g) / (g eta(a|s)) under ``rho``.

    Args:
        discriminator (TensorDictModule): the behavior discriminator; reads its ``in_keys``
            (state keys and the action) and writes a logit (*B, 1) or (*B,).
        target_policy: tau, with ``log_prob(action, tensordict) -> (*B,)``
            (:mod:`gvfrl.gvf.policies`).
        proposal: eta, with ``log_prob(action, tensordict) -> (*B,)``.

    Keyword Args:
        action_key: key of the recorded action. Default "action".
        rho_key: where rho is written. Default "rho".
        g_min (float): g is clamped to [g_min, 1 - g_min]. Default 1e-3 (choice).
        rho_range (tuple of float): rho is clipped to this range. Default (0.0, 100.0)
            (choice). A positive lower bound keeps every transition sampleable.
        chunk_size (int, optional): evaluate the discriminator on at most this many
            transitions at a time (bounds memory when extending with large batches).
    """

    def __init__(
        self,
        discriminator: TensorDictModule,
        target_policy,
        proposal,
        *,
        action_key="action",
        rho_key="rho",
        g_min: float = 1e-3,
        rho_range: Sequence[float] = (0.0, 100.0),
        chunk_size: int | None = 4096,
    ) -> None:
        super().__init__(in_keys=[], out_keys=[rho_key])
        if not 0.0 < g_min < 0.5:
            raise ValueError(f"ImportanceRatio: g_min must lie in (0, 0.5), got {g_min}")
        lo, hi = (float(v) for v in rho_range)
        if not 0.0 <= lo < hi or not math.isfinite(hi):
            raise ValueError(f"ImportanceRatio: rho_range must satisfy 0 <= low < high < inf, got {tuple(rho_range)}")
        for name, obj in (("target_policy", target_policy), ("proposal", proposal)):
            if not callable(getattr(obj, "log_prob", None)):
                raise TypeError(f"ImportanceRatio: {name} {obj!r} has no log_prob(action, tensordict) method")
        if chunk_size is not None and chunk_size < 1:
            raise ValueError(f"ImportanceRatio: chunk_size must be >= 1, got {chunk_size}")
        # Kept out of nn.Module registration on purpose (see module docstring).
        object.__setattr__(self, "_discriminator", discriminator)
        self.target_policy = target_policy
        self.proposal = proposal
        self.action_key = action_key
        self.rho_key = rho_key
        self.g_min = float(g_min)
        self.rho_range = (lo, hi)
        self.chunk_size = chunk_size

    @property
    def discriminator(self) -> nn.Module:
        """The discriminator used to compute rho (shared with its optimizer, not owned)."""
        return self._discriminator

    @discriminator.setter
    def discriminator(self, module: nn.Module) -> None:
        object.__setattr__(self, "_discriminator", module)

    @property
    def logit_bound(self) -> float:
        """|logit| limit equivalent to g in [g_min, 1 - g_min]."""
        return math.log((1.0 - self.g_min) / self.g_min)

    def _logit(self, tensordict: TensorDictBase) -> torch.Tensor:
        disc = self._discriminator
        keys = list(disc.in_keys)
        missing = [k for k in keys if k not in tensordict.keys(True)]
        if missing:
            raise KeyError(f"ImportanceRatio: discriminator inputs {missing} missing from the data written to the buffer")
        out = disc(tensordict.select(*keys))
        return out.get(disc.out_keys[0]).reshape(tensordict.shape)

    @torch.no_grad()
    def compute_rho(self, tensordict: TensorDictBase) -> torch.Tensor:
        """rho for a batch of transitions (shape ``tensordict.shape``), float32.

        Computed on the discriminator's device and returned on the data's device.
        """
        if tensordict.get(self.action_key, None) is None:
            raise KeyError(f"ImportanceRatio: key {self.action_key!r} missing from the data written to the buffer")
        disc = self._discriminator
        data_device = tensordict.get(self.action_key).device
        param = next(disc.parameters(), None)
        if param is not None and param.device != data_device:
            return self.compute_rho(tensordict.to(param.device, non_blocking=True)).to(data_device)
        action = tensordict.get(self.action_key)
        was_training = disc.training
        disc.eval()
        try:
            if tensordict.ndim == 0 or self.chunk_size is None or tensordict.shape[0] <= self.chunk_size:
                logit = self._logit(tensordict)
            else:
                step = self.chunk_size
                logit = torch.cat([self._logit(tensordict[i : i + step]) for i in range(0, tensordict.shape[0], step)])
        finally:
            disc.train(was_training)
        bound = self.logit_bound
        logit = logit.to(torch.float32).clamp(-bound, bound)
        log_tau = self.target_policy.log_prob(action, tensordict).to(torch.float32)
        log_eta = self.proposal.log_prob(action, tensordict).to(torch.float32)
        if (log_eta == -math.inf).any():
            bad = int((log_eta == -math.inf).nonzero()[0, 0])
            raise ValueError(
                f"ImportanceRatio: action {action[bad].tolist()} lies outside the support of the "
                f"proposal {self.proposal!r} (eta = 0): rho is undefined"
            )
        rho = torch.exp((log_tau - logit - log_eta).clamp(max=80.0))
        return rho.clamp(*self.rho_range)

    def attach(self, replay_buffer) -> "ImportanceRatio":
        """Appends this transform to ``replay_buffer`` at write time (``invert=True``).

        Equivalent to ``replay_buffer.append_transform(self, invert=True)``; afterwards
        :attr:`rho_bar` reads that buffer. Returns ``self``.
        """
        replay_buffer.append_transform(self, invert=True)
        object.__setattr__(self, "_buffer", replay_buffer)
        return self

    @property
    def rho_bar(self) -> float:
        """Mean stored rho of the attached buffer's current content (Algorithm 1, line 11)."""
        buffer = self.__dict__.get("_buffer")
        if buffer is None:
            raise RuntimeError("ImportanceRatio.rho_bar: attach(replay_buffer) the transform first")
        return buffer_rho_bar(buffer, self.rho_key)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``rho`` into ``tensordict`` (write time, i.e. when appended with invert=True)."""
        tensordict.set(self.rho_key, self.compute_rho(tensordict))
        return tensordict

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.forward(tensordict)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Sample time (invert=True): the stored rho is returned as is.
        return tensordict

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(tau={self.target_policy!r}, eta={self.proposal!r}, "
            f"g_min={self.g_min}, rho_range={self.rho_range}, rho_key={self.rho_key!r})"
        )


def buffer_rho_bar(replay_buffer, rho_key="rho") -> float:
    """Mean of the stored rho over a TorchRL replay buffer's current content (1/n sum rho_j).

    Reads the storage directly (no sampling, no transforms). Raises if the buffer is empty.
    """
    n = len(replay_buffer)
    if n == 0:
        raise RuntimeError("buffer_rho_bar: the replay buffer is empty")
    rho = replay_buffer.storage[:n].get(rho_key)
    return float(rho.to(torch.float64).mean())


def rho_ess(rho: torch.Tensor) -> float:
    """Kish's effective sample size of importance ratios, as a fraction of their number:
    ``(sum rho)^2 / (n sum rho^2)``.

    1 when every rho is equal (a rho-proportional draw uses the whole buffer evenly), ``k / n``
    when k transitions share all the weight equally and the rest have rho = 0; 0 when every rho
    is 0. The diagnostic for how few of the stored transitions a rho-proportional batch is
    effectively drawn from (docs/gvf.md, "How much of the data rho uses"). Raises on no values.
    """
    rho = torch.as_tensor(rho).detach().reshape(-1).to(torch.float64)
    if rho.numel() == 0:
        raise ValueError("rho_ess: no importance ratios")
    square = float((rho * rho).sum())
    if square == 0.0:
        return 0.0
    return float(rho.sum()) ** 2 / (rho.numel() * square)
