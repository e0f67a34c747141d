"""``FusedSoftUpdate``: TorchRL's ``SoftUpdate`` with one fused kernel call per step.

``torchrl.objectives.SoftUpdate.step`` moves the target parameters one tensor at a time
(``target.lerp_(source, tau)``) through TensorDict lookups, which for the small BCQ networks
costs more than the arithmetic (about 0.48 ms of a 10-14 ms BCQ update on this project's CPU;
this class: about 0.1 ms).
:class:`FusedSoftUpdate` applies the same update, theta' <- theta' + tau (theta - theta'),
with a single ``torch._foreach_lerp_`` over every (target, source) pair. Drop-in: same
constructor, same ``init_()`` checks, same ``state_dict``; the pairs are collected on the
first step and collected again whenever a parameter's storage changes (``.to()``, a
re-assigned parameter).
"""

from __future__ import annotations

import torch
from torchrl.objectives import SoftUpdate

__all__ = ["FusedSoftUpdate"]


class FusedSoftUpdate(SoftUpdate):
    """:class:`torchrl.objectives.SoftUpdate` whose ``step`` is one ``torch._foreach_lerp_``.

    Args: as ``SoftUpdate(loss_module, *, eps=None, tau=None)``; tau in (0, 1].
    """

    _aligned: bool | None = None  # the nested keys of sources and targets in the same order

    def _target_key(self, key):
        return f"target_{key}" if isinstance(key, str) else ("target_" + key[0], *key[1:])

    def _check(self) -> None:
        for name in self._target_names:  # as SoftUpdate.step: lets the loss refresh its views
            getattr(self.loss_module, name)
        src_keys = list(self._sources.keys(True, True))
        tgt_keys = list(self._targets.keys(True, True))
        for key in src_keys:
            if self._targets.get(self._target_key(key)).requires_grad:
                raise RuntimeError("FusedSoftUpdate: the target parameter is part of a graph.")
        self._aligned = [self._target_key(k) for k in src_keys] == tgt_keys

    def step(self) -> None:
        """theta' <- lerp(theta', theta, 1 - eps) for every target parameter, in one call."""
        if not self.initialized:
            raise Exception(f"{type(self).__name__} must be initialized (`init_()`) before calling step()")
        if self._aligned is None:
            self._check()
        # the leaves are looked up at every step (about 70 us for BCQ's networks), so a
        # parameter replaced since the last step (``p.data = ...``, ``.to()``) is followed
        if self._aligned:
            sources = list(self._sources.values(True, True))
            targets = list(self._targets.values(True, True))
        else:
            keys = list(self._sources.keys(True, True))
            sources = [self._sources.get(k) for k in keys]
            targets = [self._targets.get(self._target_key(k)) for k in keys]
        with torch.no_grad():
            torch._foreach_lerp_(targets, sources, 1.0 - self.eps)
