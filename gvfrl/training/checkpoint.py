"""Checkpoint pieces shared by every learner: atomic saves, RNG snapshots, CSV log truncation."""

from __future__ import annotations

import csv
import os
import random
from pathlib import Path

import numpy as np
import torch

__all__ = ["seed_everything", "rng_state", "set_rng_state", "truncate_csv_logs", "close_csv_logger",
           "flush_csv_logger", "save_atomic", "load_checkpoint"]


def seed_everything(seed: int) -> None:
    """Seeds python's ``random``, numpy's global RNG, torch's CPU RNG and every CUDA device's."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # also seeds every CUDA device (lazily when CUDA is not initialised)


def rng_state() -> dict:
    """The python, numpy, torch CPU and (when initialised) CUDA global RNG states."""
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    """Restores :func:`rng_state` (CUDA states only where CUDA is present)."""
    torch.set_rng_state(state["torch"].cpu() if torch.is_tensor(state["torch"]) else state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    cuda = state.get("cuda")
    if cuda is not None and torch.cuda.is_available():
        n = min(len(cuda), torch.cuda.device_count())
        torch.cuda.set_rng_state_all([s.cpu() for s in cuda[:n]])


def truncate_csv_logs(scalars_dir, last_step: int) -> None:
    """Drops CSVLogger rows logged after ``last_step`` (by a run killed after its checkpoint).

    Rewrites the kept rows with ``\\n`` line endings, as TorchRL's CSVLogger writes them, so a
    resumed run's files are byte-equal to an uninterrupted run's.
    """
    scalars_dir = Path(scalars_dir)
    if not scalars_dir.is_dir():
        return
    for path in scalars_dir.glob("*.csv"):
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and int(float(r[0])) <= last_step]
        with open(path, "w", newline="") as f:
            csv.writer(f, lineterminator="\n").writerows(rows)


def close_csv_logger(logger) -> None:
    """Closes a TorchRL CSVLogger's open files (they reopen in append mode on the next row)."""
    if logger is not None:
        for fd in getattr(logger.experiment, "files", {}).values():
            fd.close()
        logger.experiment.files = {}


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


def load_checkpoint(path) -> dict:
    """Loads a checkpoint onto the CPU, whatever device wrote it (models copy it to theirs)."""
    return torch.load(Path(path), map_location="cpu", weights_only=False)
