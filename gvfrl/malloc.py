"""Process allocator settings for CPU training (glibc ``mallopt``).

PyTorch's CPU allocator takes every tensor from ``malloc``. With glibc's defaults, blocks of
more than 128 KiB (raised on the fly, at most 32 MiB) are fresh ``mmap`` regions, and freed
heap memory above 128 KiB is returned to the system at once: each training step then
page-faults its activation and gradient buffers in again (a 128 x 32 x 30 x 60 float32
activation is 7,200 pages). :func:`keep_freed_memory` raises the mmap threshold to its
32 MiB maximum and stops trimming, so freed blocks are reused from the heap. Measured on
this project's 2-core machine (bench/bench_malloc.py, same code with and without): the
paper-sized GVF update +14%, GVF-DDPG +24% (the benches' baselines +15% and +45%); BCQ on
psi unchanged; the light networks -5% to -10% (two runs). Hence a switch, off by default:
``keep_freed_memory=true`` in the train and pipeline configs (on in ``+experiment=paper``
and ``torcs_paper``), or a call to :func:`keep_freed_memory` in one's own script.

It changes only the calling process, from the call on; memory freed by training stays
reserved by the process (its peak, not more). ``GVFRL_MALLOC=default`` in the environment
turns the call into a no-op, as does a C library other than glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["keep_freed_memory", "glibc_env", "MMAP_THRESHOLD_MAX"]

_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  #: glibc's largest allowed mmap threshold on 64-bit (bytes)
_TRIM_THRESHOLD = 2**31 - 1  # bytes: mallopt takes an int; trimming only above 2 GiB free
_TOP_PAD = 64 * 1024 * 1024

_applied: bool | None = None


def keep_freed_memory(force: bool = False) -> bool:
    """Sets glibc's mmap threshold to 32 MiB and disables trimming; returns True if applied.

    Args:
        force: apply even when ``GVFRL_MALLOC=default`` is set.

    Returns False (and changes nothing) on a C library without ``mallopt`` or when the
    environment variable ``GVFRL_MALLOC`` is ``default``. Calling it again is a no-op.
    """
    global _applied
    if _applied is not None and not force:
        return _applied
    if os.environ.get("GVFRL_MALLOC", "").lower() == "default" and not force:
        _applied = False
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        _applied = False
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = all(mallopt(param, value) == 1 for param, value in (
        (_M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX),
        (_M_TRIM_THRESHOLD, _TRIM_THRESHOLD),
        (_M_TOP_PAD, _TOP_PAD),
    ))
    _applied = ok
    return ok


def glibc_env() -> dict[str, str]:
    """The same settings as glibc environment variables, for a child process that cannot
    import gvfrl (e.g. a benchmark baseline in another virtual environment)."""
    return {"MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD_MAX), "MALLOC_TRIM_THRESHOLD_": str(_TRIM_THRESHOLD),
            "MALLOC_TOP_PAD_": str(_TOP_PAD)}
