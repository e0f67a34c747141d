"""The offline replay resident on a device (``replay.storage=device``).

:class:`DeviceOfflineReplay` is :class:`~gvfrl.data.OfflineReplay` with the dataset's images
and low-dimensional table copied into tensors on ``device`` (CUDA: GPU memory, so a batch
never crosses the bus; CPU: an in-memory copy instead of the memory map) and its FIFO of
(virtual index, rho) kept there too. Everything a batch needs happens on the device:

* the rho-proportional draw: a cumulative sum of the stored rho (float64, recomputed only
  after an ``extend`` or a refresh changed them, i.e. once per pushed chunk) and
  ``torch.searchsorted`` of ``u * total``, ``u ~ U[0, 1)`` (slot i is drawn with probability
  rho_i / sum_j rho_j, as with the sum tree; slots with rho = 0 are never drawn);
* the gather of (t, t + 1) rows and the flip (mirrored images, negated steering entries, by
  the same sign row as the host path).

Batches are those of :meth:`OfflineReplay.sample` (same keys, ``rho_bar`` included), and a
batch of given virtual indices is identical to the host gather's (tested). The random draws
come from a generator on the device, so the two storages draw different (equally distributed)
batches from the same seed. ``state_dict`` holds the FIFO (moved to the CPU) and the generator.

:func:`make_offline_replay` chooses the storage: ``"host"``, ``"device"``, or ``"auto"`` =
device when it is CUDA and the copy fits in ``max_fraction`` of its free memory, else host.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from ..training.device import generator_state, restore_generator
from .importance import ImportanceRatio
from .replay import OfflineReplay

__all__ = ["DeviceOfflineReplay", "make_offline_replay", "STORAGES"]

STORAGES = ("auto", "device", "host")


def dataset_bytes(dataset: TensorDictBase) -> int:
    """Bytes of the images (the part a device copy is made of)."""
    pix = dataset.get("pixels")
    return pix.numel() * pix.element_size()


def make_offline_replay(dataset: TensorDictBase, capacity: int, *, storage: str = "host", device="cpu",
                        max_fraction: float = 0.8, **kwargs) -> OfflineReplay:
    """An :class:`OfflineReplay` (host memmap) or :class:`DeviceOfflineReplay` (module docstring)."""
    if storage not in STORAGES:
        raise ValueError(f"replay storage {storage!r}: expected one of {' | '.join(STORAGES)}")
    device = torch.device(device)
    if storage == "auto":
        storage = "host"
        one_frame = tuple(int(v) for v in kwargs.get("frame_lags", (0,))) == (0,)
        if device.type == "cuda" and one_frame:  # the device replay gathers one frame per row
            free, _ = torch.cuda.mem_get_info(device)
            if dataset_bytes(dataset) * 1.1 < max_fraction * free:
                storage = "device"
    if storage == "device":
        return DeviceOfflineReplay(dataset, capacity, device=device, **kwargs)
    return OfflineReplay(dataset, capacity, **kwargs)


class DeviceOfflineReplay(OfflineReplay):
    """FIFO of virtual indices and rho, dataset and draw resident on ``device`` (module docstring).

    Args: as :class:`OfflineReplay`, plus ``device``. ``generator`` (optional) is replaced by a
    generator on the device seeded from it.
    """

    def __init__(self, dataset: TensorDictBase, capacity: int, *, importance: ImportanceRatio | None = None,
                 cumulant_keys: Sequence[str] = ("alpha", "beta"), flip: bool = True,
                 generator: torch.Generator | None = None, device="cpu", frame_lags: Sequence[int] = (0,)) -> None:
        if tuple(int(v) for v in frame_lags) != (0,):
            raise ValueError(f"replay.storage=device gathers one frame per row; frame_lags={list(frame_lags)} "
                             "stacks several: use replay.storage=host")
        super().__init__(dataset, capacity, importance=importance, cumulant_keys=cumulant_keys, flip=flip,
                         generator=generator)
        self.buffer = None  # the host buffer of the parent is not used
        self.device = torch.device(device)
        seed = int(torch.randint(2**62, (1,), generator=self.generator)) if generator is not None else 0
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        pix = torch.from_numpy(np.ascontiguousarray(self._pixels_np))
        # on the CPU an in-memory copy (not the memory map); elsewhere the copy to the device
        self._pix = pix.clone() if self.device.type == "cpu" else pix.to(self.device)
        self._low_t = torch.from_numpy(self._low).to(self.device)
        self._sign = torch.from_numpy(self._low_sign).to(self.device)
        self._has_next_dev = self._has_next.to(self.device)
        self._vindex = torch.zeros(self.capacity, dtype=torch.int64, device=self.device)
        self._rho = torch.zeros(self.capacity, dtype=torch.float32, device=self.device)
        self._cursor = 0
        self._size = 0
        self._cdf: torch.Tensor | None = None

    # ----------------------------------------------------------------- content
    def __len__(self) -> int:
        return self._size

    def _total(self) -> torch.Tensor:
        return self._cumsum()[-1]

    def _cumsum(self) -> torch.Tensor:
        """The prefix sums of the stored rho, recomputed (and checked, one host read) only after
        the content changed: a draw itself reads nothing back."""
        if self._cdf is None:
            self._cdf = torch.cumsum(self._rho[: self._size].to(torch.float64), 0)
            if self._size and not float(self._cdf[-1]) > 0:
                self._cdf = None
                raise RuntimeError("rho-proportional sampling: every stored rho is 0")
        return self._cdf

    @property
    def rho_bar(self) -> float:
        """Mean stored rho over the buffer's current content (Algorithm 1, line 11)."""
        if self._size == 0:
            raise RuntimeError(f"{type(self).__name__}.rho_bar: the buffer is empty")
        return float(self._total()) / self._size

    def stored_rho(self) -> torch.Tensor:
        """The stored rho of the buffer's current content, in storage order."""
        return self._rho[: self._size]

    def stored(self) -> TensorDict:
        """The current content (``vindex``, ``rho``) in storage order."""
        n = self._size
        return TensorDict({"vindex": self._vindex[:n], self.rho_key: self._rho[:n]}, [n])

    def extend(self, vindex: torch.Tensor, rho: torch.Tensor | None = None) -> torch.Tensor:
        """Pushes transitions (oldest first) into the FIFO; returns the slots written."""
        vindex = torch.as_tensor(vindex).long().reshape(-1)
        self._check_vindex(vindex.cpu())
        if rho is None:
            if self.importance is None:
                raise ValueError("DeviceOfflineReplay.extend: no ImportanceRatio configured, pass rho explicitly")
            rho = self.importance.compute_rho(self.gather(vindex.to(self.device), with_next=False))
        rho = torch.as_tensor(rho, dtype=torch.float32).reshape(-1).to(self.device)
        if rho.shape != vindex.shape:
            raise ValueError(f"DeviceOfflineReplay.extend: rho has shape {tuple(rho.shape)}, expected {tuple(vindex.shape)}")
        if not bool(torch.isfinite(rho).all()) or bool((rho < 0).any()):
            raise ValueError("DeviceOfflineReplay.extend: rho must be finite and >= 0")
        total = vindex.numel()
        slots = (self._cursor + torch.arange(total, device=self.device)) % self.capacity
        if total > self.capacity:  # only the newest capacity items survive, as in a FIFO
            slots, vindex, rho = slots[-self.capacity:], vindex[-self.capacity:], rho[-self.capacity:]
        self._vindex[slots] = vindex.to(self.device)
        self._rho[slots] = rho
        self._cursor = (self._cursor + total) % self.capacity
        self._size = min(self.capacity, self._size + total)
        self._cdf = None
        return slots

    @torch.no_grad()
    def refresh_rho(self, importance: ImportanceRatio | None = None, chunk_size: int = 4096) -> None:
        """Recomputes every stored rho with the (newer) discriminator."""
        importance = importance or self.importance
        if importance is None:
            raise ValueError("DeviceOfflineReplay.refresh_rho: no ImportanceRatio available")
        for start in range(0, self._size, chunk_size):
            end = min(self._size, start + chunk_size)
            td = self.gather(self._vindex[start:end], with_next=False)
            self._rho[start:end] = importance.compute_rho(td).to(self.device, torch.float32)
        self._cdf = None

    # ------------------------------------------------------------------ draws
    def _sample_index(self, batch_size: int, mode: str):
        if mode not in ("rho", "uniform"):
            raise ValueError(f"sample mode must be one of ('rho', 'uniform'), got {mode!r}")
        n = self._size
        if n == 0:
            raise RuntimeError(f"{type(self).__name__}.sample: the buffer is empty")
        if mode == "uniform":
            return torch.randint(n, (batch_size,), generator=self.generator, device=self.device), None
        cdf = self._cumsum()
        total = cdf[-1]
        u = torch.rand(batch_size, generator=self.generator, device=self.device, dtype=torch.float64) * total
        index = torch.searchsorted(cdf, u, right=True).clamp_(max=n - 1)
        return index, total / n

    def sample(self, batch_size: int, mode: str = "rho", *, with_next: bool = True) -> TensorDict:
        """A batch as :meth:`OfflineReplay.sample` returns it, built on the device."""
        index, rho_bar = self._sample_index(batch_size, mode)
        extra = {self.rho_key: torch.index_select(self._rho, 0, index), "index": index}
        if rho_bar is not None:
            extra["rho_bar"] = rho_bar.to(torch.float32).expand(batch_size).clone()
        return self._gather_device(torch.index_select(self._vindex, 0, index), with_next, extra)

    # ----------------------------------------------------------------- gather
    def gather(self, vindex: torch.Tensor, *, with_next: bool = True) -> TensorDict:
        """The transitions of the given virtual indices (as :meth:`OfflineReplay.gather`)."""
        return self._gather_device(vindex.long().to(self.device), with_next, {})

    def _gather_device(self, vindex: torch.Tensor, with_next: bool, extra: dict) -> TensorDict:
        rows = vindex >> 1
        n = rows.numel()
        flipped = (vindex & 1).bool() if self.flip else None
        col = self._low_cols

        # s and s' rows gathered (and mirrored) together: rows (t, t + 1) interleaved
        k = 2 if with_next else 1
        r = torch.stack([rows, rows + 1], 1).reshape(-1) if with_next else rows
        # index_select: 10x faster than advanced indexing for uint8 images on the CPU
        pix, low = torch.index_select(self._pix, 0, r), torch.index_select(self._low_t, 0, r)
        if flipped is not None:
            f = flipped.repeat_interleave(k) if with_next else flipped
            if self.device.type != "cuda":  # on the CPU: only the mirrored rows are flipped
                mirror = f.nonzero().squeeze(-1)
                if mirror.numel():
                    pix.index_copy_(0, mirror, pix.index_select(0, mirror).flip(-1))
                    low.index_copy_(0, mirror, low.index_select(0, mirror) * self._sign)
            else:  # on CUDA: no host sync, one select over the batch
                pix = torch.where(f[:, None, None, None], pix.flip(-1), pix)
                low = torch.where(f[:, None], low * self._sign, low)
        pix = pix.view(n, k, *pix.shape[1:])
        low = low.view(n, k, low.shape[-1])
        pix0, low0 = pix[:, 0], low[:, 0]
        now = {"pixels": pix0, "speed": low0[:, col["speed"]], "last_action": low0[:, col["last_action"]],
               "action": low0[:, col["action"]], "vindex": vindex, **extra}
        if with_next:
            pix1, low1 = pix[:, 1], low[:, 1]
            zeros = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
            now["next"] = TensorDict._new_unsafe(
                {"pixels": pix1, "speed": low1[:, col["speed"]], "last_action": low1[:, col["last_action"]],
                 "cumulant": low1[:, col["cumulant"]], "terminated": zeros, "done": zeros},
                batch_size=torch.Size([n]))
        return TensorDict._new_unsafe(now, batch_size=torch.Size([n]))

    # ------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        n = self._size
        return {"device_fifo": {"vindex": self._vindex[:n].cpu(), "rho": self._rho[:n].cpu(),
                                "cursor": self._cursor, "size": n},
                "generator": generator_state(self.generator)}

    def load_state_dict(self, state: dict) -> None:
        if "device_fifo" not in state:
            raise ValueError("DeviceOfflineReplay: the checkpoint holds a host replay (replay.storage=host); "
                             "resume with the storage it was written with")
        fifo = state["device_fifo"]
        n = int(fifo["size"])
        self._vindex.zero_(), self._rho.zero_()
        self._vindex[:n] = fifo["vindex"].to(self.device)
        self._rho[:n] = fifo["rho"].to(self.device)
        self._cursor, self._size, self._cdf = int(fifo["cursor"]), n, None
        restore_generator(self.generator, state["generator"], "DeviceOfflineReplay generator")
