"""Devices and compiled update steps.

``device``: ``"auto"`` (CUDA when available, else CPU), ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.

``compile`` / ``cudagraphs`` (the flags of TorchRL's sota-implementations): an update step
(a function of TensorDicts doing forward, backward and optimizer steps, returning a dict of
tensors) is wrapped with ``torch.compile`` and, on CUDA, with tensordict's
``CudaGraphModule`` (captured once after ``warmup`` eager calls, then replayed). Inside a graph
the optimizers must be capturable and no value may be read back to the host: the learners'
steps return metrics as device tensors, read only at logging time. TorchRL warns that CUDA
graphs can give silently wrong results: ``tests/test_engine.py`` checks compiled against eager
parameters after several steps (CPU in CI, the graphed path where CUDA is present).
"""

from __future__ import annotations

from typing import Callable

import torch

__all__ = ["resolve_device", "compile_step", "DEVICE_CHOICES", "generator_state", "restore_generator"]

DEVICE_CHOICES = "auto | cpu | cuda | cuda:N"


def resolve_device(device: str | torch.device | None = "auto", where: str = "device") -> torch.device:
    """The torch device of a ``device`` option; a CUDA device that is absent is a named error."""
    if isinstance(device, torch.device):
        spec = str(device)
    else:
        spec = "auto" if device is None else str(device).strip().lower()
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(spec)
    except (RuntimeError, ValueError):
        raise ValueError(f"{where}={device!r}: expected {DEVICE_CHOICES}") from None
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"{where}={device!r}: expected {DEVICE_CHOICES}")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"{where}={device!r}: CUDA is not available on this machine "
                             f"(torch {torch.__version__}); use {where}=cpu or {where}=auto")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"{where}={device!r}: only {torch.cuda.device_count()} CUDA device(s)")
    return dev


def compile_step(step: Callable, *, compile: bool = False, cudagraphs: bool = False,
                 device: torch.device = torch.device("cpu"), mode: str | None = None,
                 warmup: int = 5, where: str = "") -> Callable:
    """``step`` wrapped as the flags say (unchanged when both are False).

    ``mode``: torch.compile's mode; default "reduce-overhead" when compiling without CUDA
    graphs on CUDA, else torch's default (as the sota-implementations choose).
    """
    prefix = f"{where}: " if where else ""
    if cudagraphs and torch.device(device).type != "cuda":
        raise ValueError(f"{prefix}cudagraphs=true needs a CUDA device (device is {device}); "
                         "use cudagraphs=false on the CPU")
    if compile:
        if mode is None and not cudagraphs and torch.device(device).type == "cuda":
            mode = "reduce-overhead"
        step = torch.compile(step, mode=mode)
    if cudagraphs:
        from tensordict.nn import CudaGraphModule
        # no in_keys/out_keys: the generic path, which copies every tensor of the (TensorDict)
        # arguments into the graph's static inputs and clones the dict of outputs at replay
        step = CudaGraphModule(step, warmup=warmup)
    return step


def generator_state(generator: torch.Generator) -> dict:
    """A generator's state tagged with its device type (for checkpoints)."""
    return {"device": generator.device.type, "state": generator.get_state()}


def restore_generator(generator: torch.Generator, saved, where: str = "generator") -> None:
    """Restores :func:`generator_state` (or a bare state of earlier checkpoints).

    A state written by a generator on another device type cannot be set (CPU and CUDA
    generators keep different states): the generator is then re-seeded from the saved state's
    bytes, deterministically, with a warning; the run continues, not bit-exactly.
    """
    import warnings
    state = saved["state"] if isinstance(saved, dict) else saved
    kind = saved.get("device") if isinstance(saved, dict) else None
    if kind is None or kind == generator.device.type:
        try:
            generator.set_state(state)
            return
        except RuntimeError:
            if kind is not None:
                raise
    seed = int.from_bytes(bytes(state.to(torch.uint8).flatten()[-8:].tolist()), "little") & (2**63 - 1)
    generator.manual_seed(seed)
    warnings.warn(f"{where}: the checkpoint's state was written on another device type "
                  f"({kind or 'unknown'}), this generator is on {generator.device.type}: re-seeded "
                  "from it; the resumed run is not a bit-exact continuation", RuntimeWarning)
