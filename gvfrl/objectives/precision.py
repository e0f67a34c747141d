"""Mixed precision for the losses: network forwards under ``torch.autocast``.

Parameters, optimizer state and the loss arithmetic stay float32: a loss casts its networks'
outputs back to float32 before it builds targets and errors, so only the networks' internal
arithmetic runs in the lower precision. On CPUs with AMX or AVX512-BF16 (recent Xeons)
bfloat16 convolutions and matrix products run 1.5-3x faster (``bench/bench_gvf.py``); on
CPUs without them bfloat16 is emulated and slower.
"""

from __future__ import annotations

import contextlib

import torch

__all__ = ["AUTOCAST_DTYPES", "PRECISIONS", "check_autocast_dtype", "autocast", "precision_dtype"]

AUTOCAST_DTYPES = (None, torch.bfloat16, torch.float16)
#: config names of the precisions (``precision: bf16`` in the Hydra configs)
PRECISIONS = {"fp32": None, "bf16": torch.bfloat16}


def check_autocast_dtype(owner: str, dtype) -> None:
    """Raises a ValueError naming ``owner`` unless ``dtype`` is None, bfloat16 or float16."""
    if dtype not in AUTOCAST_DTYPES:
        raise ValueError(f"{owner}: autocast_dtype must be None, torch.bfloat16 or torch.float16, got {dtype}")


def autocast(dtype, device: torch.device | str = "cpu"):
    """``torch.autocast`` on ``device`` with ``dtype``; a no-op context for ``dtype=None``."""
    if dtype is None:
        return contextlib.nullcontext()
    device_type = device.type if isinstance(device, torch.device) else str(device).split(":")[0]
    return torch.autocast(device_type=device_type, dtype=dtype)


def precision_dtype(precision: str, field: str = "precision"):
    """The autocast dtype of a config precision name ("fp32" -> None, "bf16" -> bfloat16)."""
    if precision not in PRECISIONS:
        raise ValueError(f"{field} must be one of {sorted(PRECISIONS)}, got {precision!r}")
    return PRECISIONS[precision]
