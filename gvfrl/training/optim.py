"""The optimizer of every learner."""

from __future__ import annotations

import torch

__all__ = ["make_adam"]


def make_adam(params, lr: float, fused: bool = True, *, capturable: bool = False) -> torch.optim.Adam:
    """Adam with fused kernels when asked and supported, else the foreach implementation.

    ``capturable=True`` keeps the step counters on the parameters' device (needed inside CUDA
    graphs).
    """
    params = list(params)
    kw = {"capturable": True} if capturable else {}
    if fused:
        try:
            return torch.optim.Adam(params, lr=lr, fused=True, **kw)
        except (RuntimeError, TypeError):
            pass
    return torch.optim.Adam(params, lr=lr, foreach=True, **kw)
