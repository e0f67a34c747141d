"""Behavior-discriminator loss for an unknown behavior policy mu (Algorithm 1, lines 15-17).

A discriminator g(a, s) in (0, 1) (a network with one logit output) is trained with binary
cross-entropy on a uniformly drawn minibatch of state-action pairs from the data: a random
half of the pairs keep their recorded action and are labelled 1, the other half get an action
drawn from a known proposal eta(a | s) and are labelled 0. At the optimum

    g*(a, s) = mu(a|s) / (mu(a|s) + eta(a|s)),   so   mu(a|s) = g / (1 - g) * eta(a|s),

which :class:`gvfrl.data.ImportanceRatio` turns into rho = tau / mu_hat.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch.nn import functional as F

from torchrl.objectives.common import LossModule

from .gvf import reduce_per_sample
from .precision import autocast, check_autocast_dtype

__all__ = ["BehaviorLoss"]


class BehaviorLoss(LossModule):
    """Binary cross-entropy loss of the behavior discriminator g(a, s).

    Args:
        discriminator (TensorDictModule): reads the state keys and the action key, writes a
            logit of shape (*B, 1) or (*B,) under ``logit``.
        proposal: the proposal eta, an object with ``sample(shape) -> (*shape, action_dim)``
            (e.g. :class:`gvfrl.gvf.policies.UniformBox`).

    Keyword Args:
        proposal_fraction (float): fraction of the batch whose action is replaced by a
            proposal sample and labelled 0 (paper: one half).
        reduction (str): "mean" (default), "sum" or "none".
        autocast_dtype (torch.dtype, optional): run the discriminator under
            ``torch.autocast`` with this dtype; the logits are cast back to float32 before
            the loss. Default ``None``: plain float32.

    Returns (forward): a TensorDict with ``loss_behavior`` and detached diagnostics:
    ``accuracy`` (fraction classified right at threshold 0.5), ``g_data`` (mean g on the
    recorded actions), ``g_proposal`` (mean g on the proposal actions).
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys of :class:`BehaviorLoss` (rename with ``set_keys``).

        Attributes:
            action: the recorded action, replaced by proposal samples for the label-0 half.
                Default "action".
            logit: the discriminator's output key. Default "behavior_logit".
            label: where the 0/1 labels are written in the returned batch. Default
                "behavior_label".
        """

        action: NestedKey = "action"
        logit: NestedKey = "behavior_logit"
        label: NestedKey = "behavior_label"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_behavior", "accuracy", "g_data", "g_proposal"]

    discriminator: TensorDictModule
    discriminator_params: TensorDictParams
    target_discriminator_params: TensorDictParams

    def __init__(
        self,
        discriminator: TensorDictModule,
        proposal,
        *,
        proposal_fraction: float = 0.5,
        reduction: str = "mean",
        autocast_dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        check_autocast_dtype("BehaviorLoss", autocast_dtype)
        self.autocast_dtype = autocast_dtype
        if not hasattr(discriminator, "in_keys"):
            raise TypeError("BehaviorLoss: discriminator must be a TensorDictModule (with in_keys/out_keys)")
        if not callable(getattr(proposal, "sample", None)):
            raise TypeError(f"BehaviorLoss: proposal {proposal!r} has no sample(shape) method")
        if not 0.0 < proposal_fraction < 1.0:
            raise ValueError(f"BehaviorLoss: proposal_fraction must be in (0, 1), got {proposal_fraction}")
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"BehaviorLoss: reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        self.convert_to_functional(discriminator, "discriminator")
        self.proposal = proposal
        self.proposal_fraction = proposal_fraction
        self.reduction = reduction
        self._in_keys = None

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()

    def _set_in_keys(self) -> None:
        self._in_keys = list(dict.fromkeys([*self.discriminator.in_keys, self.tensor_keys.action]))

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, value):
        self._in_keys = value

    def relabel(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The modified minibatch B-hat: a random half of the actions replaced by eta samples.

        Returns a shallow copy of the discriminator's inputs with the new actions and a float
        label (1: recorded action, 0: proposal action) under the ``label`` key.
        """
        if tensordict.ndim != 1:
            raise ValueError(f"BehaviorLoss: expected a 1-D batch, got batch_size {tuple(tensordict.shape)}")
        action = tensordict.get(self.tensor_keys.action, None)
        if action is None:
            raise KeyError(f"BehaviorLoss: key {self.tensor_keys.action!r} missing from the input")
        n = tensordict.shape[0]
        n_prop = int(round(n * self.proposal_fraction))
        if n < 2 or n_prop in (0, n):
            raise ValueError(f"BehaviorLoss: a batch of {n} cannot be split with proposal_fraction={self.proposal_fraction}")
        chosen = torch.randperm(n, device=action.device)[:n_prop]
        new_action = action.clone()
        sampled = self.proposal.sample((n_prop,)).to(device=action.device, dtype=action.dtype)
        if sampled.shape != new_action[chosen].shape:
            raise ValueError(
                f"BehaviorLoss: proposal.sample(({n_prop},)) gave shape {tuple(sampled.shape)}, "
                f"expected {tuple(new_action[chosen].shape)}"
            )
        new_action[chosen] = sampled
        label = torch.ones(n, dtype=torch.float32, device=action.device)
        label[chosen] = 0.0
        keys = [k for k in self.discriminator.in_keys if k != self.tensor_keys.action]
        out = tensordict.select(*keys).clone(False)
        out.set(self.tensor_keys.action, new_action)
        out.set(self.tensor_keys.label, label)
        return out

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """BCE-with-logits loss on the relabelled minibatch."""
        batch = self.relabel(tensordict)
        with self.discriminator_params.to_module(self.discriminator), \
                autocast(self.autocast_dtype, batch.device or "cpu"):
            batch = self.discriminator(batch)
        logit = batch.get(self.tensor_keys.logit, None)
        if logit is None:
            raise KeyError(f"BehaviorLoss: the discriminator wrote no {self.tensor_keys.logit!r} "
                           f"(its out_keys: {self.discriminator.out_keys}); set_keys(logit=...) "
                           f"must name its output")
        logit = logit.reshape(batch.shape).to(torch.float32)
        label = batch.get(self.tensor_keys.label)
        loss = reduce_per_sample(F.binary_cross_entropy_with_logits(logit, label, reduction="none"), self.reduction)
        with torch.no_grad():
            g = torch.sigmoid(logit)
            data = label > 0.5
            accuracy = ((g > 0.5) == data).float().mean()
        return TensorDict(
            {
                "loss_behavior": loss,
                "accuracy": accuracy,
                "g_data": g[data].mean(),
                "g_proposal": g[~data].mean(),
            },
            batch_size=[],
        )
