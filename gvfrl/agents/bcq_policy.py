"""Deployable BCQ policy: sample n candidate actions from the VAE, perturb them, keep the argmax of Q1."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

__all__ = ["BCQPolicy"]


def _tensor_module(module: nn.Module) -> nn.Module:
    return module.module if isinstance(module, TensorDictModule) else module


class BCQPolicy(TensorDictModuleBase):
    """BCQ action selection as a TensorDict module (usable as the policy of a TorchRL rollout).

    For each state: repeat it ``num_samples`` times, decode candidate actions from the VAE's
    clipped prior, perturb them with the actor xi, evaluate Q1 and write the best candidate to
    ``action_key``. Runs without gradient.

    Args:
        actor: perturbation actor ``actor(state, action) -> action``.
        qvalue: critics ``qvalue(state, action) -> (num_q, *batch, 1)``; member 0 (Q1) ranks.
        vae: VAE with ``decode(state) -> action``.
        num_samples: candidates per state (default 10, the training target's count; the
            reference code uses 100 at deployment).
        state_key: key of the state vector (``"psi"`` for GVF-BCQ).
        action_key: key written (``"action"``: ``[steer rad, target speed m/s]`` on the Jackal).
        feature_extractor: optional TensorDictModule run first, writing ``state_key`` from raw
            observation keys (E2E-BCQ); its in_keys become the policy's in_keys.
    """

    def __init__(
        self,
        actor: nn.Module,
        qvalue: nn.Module,
        vae: nn.Module,
        *,
        num_samples: int = 10,
        state_key: NestedKey = "psi",
        action_key: NestedKey = "action",
        feature_extractor: TensorDictModuleBase | None = None,
    ) -> None:
        super().__init__()
        if int(num_samples) < 1:
            raise ValueError(f"BCQPolicy: num_samples must be >= 1, got {num_samples}")
        self.actor = _tensor_module(actor)
        self.qvalue = _tensor_module(qvalue)
        self.vae = _tensor_module(vae)
        if not callable(getattr(self.vae, "decode", None)):
            raise TypeError(f"BCQPolicy: vae ({type(self.vae).__name__}) has no decode method")
        self.num_samples = int(num_samples)
        self.state_key, self.action_key = state_key, action_key
        self.feature_extractor = feature_extractor
        self.in_keys = list(feature_extractor.in_keys) if feature_extractor is not None else [state_key]
        self.out_keys = [action_key]

    @torch.no_grad()
    def select_action(self, state: torch.Tensor) -> torch.Tensor:
        """Best of ``num_samples`` perturbed candidates for each state; ``(*batch, S) -> (*batch, A)``."""
        batch = state.shape[:-1]
        flat = state.reshape(-1, state.shape[-1])
        n = self.num_samples
        if all(callable(getattr(m, f, None)) for m, f in
               ((self.vae, "decode_repeated"), (self.actor, "forward_repeated"), (self.qvalue, "q1_repeated"))):
            candidates = self.actor.forward_repeated(flat, self.vae.decode_repeated(flat, n), n)
            q1 = self.qvalue.q1_repeated(flat, candidates, n)
        else:
            rep = flat.repeat_interleave(n, 0)
            candidates = self.actor(rep, self.vae.decode(rep))
            q1_fn = getattr(self.qvalue, "q1", None)
            q1 = q1_fn(rep, candidates) if callable(q1_fn) else self.qvalue(rep, candidates)[0]
        q1 = q1.reshape(-1, n)
        best = q1.argmax(-1)
        chosen = candidates.reshape(-1, n, candidates.shape[-1])[torch.arange(flat.shape[0]), best]
        return chosen.reshape(*batch, candidates.shape[-1])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``action_key`` (and the state key when an extractor runs) into ``tensordict``."""
        with torch.no_grad():
            if self.feature_extractor is not None:
                tensordict = self.feature_extractor(tensordict)
            state = tensordict.get(self.state_key, None)
            if state is None:
                raise KeyError(f"BCQPolicy: input has no state key {self.state_key!r}")
            tensordict.set(self.action_key, self.select_action(state))
        return tensordict
