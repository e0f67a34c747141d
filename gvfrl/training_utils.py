"""Small pieces every trainer shares: the optimizer, RNG snapshots, CSV log truncation."""

from __future__ import annotations

import csv
import os
import random
from pathlib import Path

import numpy as np
import torch

__all__ = ["make_adam", "rng_state", "set_rng_state", "truncate_csv_logs", "flush_csv_logger",
           "save_atomic"]


def make_adam(params, lr: float, fused: bool = True) -> torch.optim.Adam:
    """Adam with fused kernels when asked and supported, else the foreach implementation."""
    params = list(params)
    if fused:
        try:
            return torch.optim.Adam(params, lr=lr, fused=True)
        except (RuntimeError, TypeError):
            pass
    return torch.optim.Adam(params, lr=lr, foreach=True)


def rng_state() -> dict:
    """The torch, numpy and python global RNG states (for exact resume)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_rng_state(state: dict) -> None:
    """Restores :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def truncate_csv_logs(scalars_dir, last_step: int) -> None:
    """Drops CSVLogger rows logged after ``last_step`` (by a run killed after its checkpoint)."""
    scalars_dir = Path(scalars_dir)
    if not scalars_dir.is_dir():
        return
    for path in scalars_dir.glob("*.csv"):
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and int(float(r[0])) <= last_step]
        with open(path, "w", newline="") as f:
            csv.writer(f).writerows(rows)


def flush_csv_logger(logger) -> None:
    """Flushes the files of a TorchRL CSVLogger (None: nothing)."""
    if logger is not None:
        for fd in getattr(logger.experiment, "files", {}).values():
            fd.flush()


def save_atomic(state: dict, path) -> Path:
    """``torch.save`` into ``<path>.tmp`` then rename: a kill never leaves a half checkpoint."""
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path
