"""Replay buffers of the GVF learner.

:class:`OfflineReplay` serves the offline algorithm (Algorithm 2) from the processed,
memory-mapped dataset (docs/conventions.md, "The processed dataset"). It stores only a
*virtual index* and rho per transition, never image copies, in a FIFO TorchRL
``TensorDictReplayBuffer`` (``LazyTensorStorage`` + ``PrioritizedSampler(alpha=1,
beta=0)``, priority = rho). The pixels, speed, last_action, action and cumulant of s and s'
are gathered from the dataset at sample time: the transition at row t is (row t, action[t],
row t + 1) with cumulant [alpha[t+1], beta[t+1]].

Flip augmentation (choice, docs/gvf.md): *virtual indices*. Transition row t has the two
virtual indices ``2 t`` (as recorded) and ``2 t + 1`` (mirrored, :mod:`gvfrl.data.flip`).
Each enters the buffer separately with its own rho, computed on the mirrored state and
action, so the stored ratio is right for what is sampled (a random flip at sample time would
reuse the unflipped rho). The flipped copy doubles the data as in the paper and costs 16
bytes per item.

:class:`TransitionReplay` is the online counterpart: whole transitions (as a TorchRL
collector yields them) are stored, rho is written by :class:`~gvfrl.data.ImportanceRatio`
attached at write time.

Both expose the same interface to :class:`gvfrl.gvf.trainer.GVFTrainer`: ``extend``,
``sample(batch_size, mode="rho" | "uniform")``, ``rho_bar``, ``refresh_rho``,
``state_dict`` / ``load_state_dict`` and ``len``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

from .dataset import EXPECTED
from .flip import flip_tensors_
from .importance import ImportanceRatio

__all__ = ["OfflineReplay", "TransitionReplay", "check_dataset", "DATASET_FIELDS"]

#: Dataset fields the replay needs: (dtype, trailing shape); ``None`` = image (C, H, W). The
#: layout itself is defined once, in :data:`gvfrl.data.dataset.EXPECTED`.
DATASET_FIELDS: dict[str, tuple[torch.dtype, tuple[int, ...] | None]] = {
    k: (getattr(torch, EXPECTED[k][0]), EXPECTED[k][1])
    for k in ("pixels", "speed", "last_action", "action", "alpha", "beta", "done")
}

_SAMPLE_MODES = ("rho", "uniform")


def check_dataset(dataset: TensorDictBase, cumulant_keys: Sequence[str] = ("alpha", "beta")) -> None:
    """Raises a ValueError naming the field if ``dataset`` does not follow the dataset layout."""
    if not isinstance(dataset, TensorDictBase):
        raise TypeError(f"dataset must be a TensorDict (TensorDict.load_memmap(<out>/data)), got {type(dataset).__name__}")
    if dataset.ndim != 1 or dataset.shape[0] < 2:
        raise ValueError(f"dataset must have batch size [N] with N >= 2, got {tuple(dataset.shape)}")
    fields = dict(DATASET_FIELDS)
    for key in cumulant_keys:
        fields.setdefault(key, (torch.float32, ()))
    for key, (dtype, trailing) in fields.items():
        if key not in dataset.keys():
            raise ValueError(f"dataset field {key!r} is missing (present: {sorted(dataset.keys())})")
        value = dataset.get(key)
        if value.dtype != dtype:
            raise ValueError(f"dataset field {key!r} has dtype {value.dtype}, expected {dtype}")
        shape = tuple(value.shape[1:])
        if trailing is None:
            if len(shape) != 3:
                raise ValueError(f"dataset field {key!r} has shape {tuple(value.shape)}, expected (N, C, H, W)")
        elif shape != trailing:
            raise ValueError(f"dataset field {key!r} has shape {tuple(value.shape)}, expected (N, {', '.join(map(str, trailing))})")


def _prioritized_buffer(capacity: int, generator: torch.Generator, rho_key: str) -> TensorDictReplayBuffer:
    if capacity < 1:
        raise ValueError(f"replay capacity must be >= 1, got {capacity}")
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity),
        sampler=PrioritizedSampler(capacity, alpha=1.0, beta=0.0),
        priority_key=rho_key,
    )
    rb.set_rng(generator)
    return rb


class _ReplayBase:
    """Shared part: a prioritized FIFO buffer with rho as the priority."""

    rho_key = "rho"

    def __init__(self, capacity: int, generator: torch.Generator | None) -> None:
        self.capacity = int(capacity)
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.buffer = _prioritized_buffer(self.capacity, self.generator, self.rho_key)

    def __len__(self) -> int:
        return len(self.buffer)

    @property
    def rho_bar(self) -> float:
        """Mean stored rho over the buffer's current content (Algorithm 1, line 11)."""
        n = len(self.buffer)
        if n == 0:
            raise RuntimeError(f"{type(self).__name__}.rho_bar: the buffer is empty")
        return float(self.buffer.storage[:n].get(self.rho_key).to(torch.float64).mean())

    def _sample_index(self, batch_size: int, mode: str) -> torch.Tensor:
        if mode not in _SAMPLE_MODES:
            raise ValueError(f"sample mode must be one of {_SAMPLE_MODES}, got {mode!r}")
        n = len(self.buffer)
        if n == 0:
            raise RuntimeError(f"{type(self).__name__}.sample: the buffer is empty")
        if mode == "uniform":
            return torch.randint(n, (batch_size,), generator=self.generator)
        index, _ = self.buffer.sampler.sample(self.buffer.storage, batch_size)
        return index

    def state_dict(self) -> dict:
        """Buffer content (storage, sum tree, FIFO cursor) and the sampling RNG state."""
        return {"buffer": self.buffer.state_dict(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict`."""
        self.buffer.load_state_dict(state["buffer"])
        self.generator.set_state(state["generator"])
        self.buffer.set_rng(self.generator)


class OfflineReplay(_ReplayBase):
    """FIFO replay of dataset row indices and rho, gathering images at sample time.

    Args:
        dataset (TensorDict): the processed dataset, batch size [N] (usually memory-mapped,
            ``TensorDict.load_memmap``), with the fields of :data:`DATASET_FIELDS`.
        capacity (int): buffer capacity in transitions (paper: 500k); the oldest are dropped.

    Keyword Args:
        importance (ImportanceRatio, optional): computes rho at write time from the current
            discriminator; without it ``extend`` needs explicit ``rho`` values.
        cumulant_keys (sequence of str): dataset fields forming the cumulant, in order.
            Default ("alpha", "beta").
        flip (bool): accept flipped virtual indices (2 t + 1). Default True.
        generator (torch.Generator, optional): RNG of the samplers (checkpointed).
    """

    def __init__(
        self,
        dataset: TensorDictBase,
        capacity: int,
        *,
        importance: ImportanceRatio | None = None,
        cumulant_keys: Sequence[str] = ("alpha", "beta"),
        flip: bool = True,
        generator: torch.Generator | None = None,
    ) -> None:
        check_dataset(dataset, cumulant_keys)
        super().__init__(capacity, generator)
        self.dataset = dataset
        self.importance = importance
        self.cumulant_keys = tuple(cumulant_keys)
        self.flip = flip
        self.n_rows = dataset.shape[0]
        keys = ("pixels", "speed", "last_action", "action", "done", *self.cumulant_keys)
        # Plain tensors over the memory maps: indexing them skips TensorDict overhead.
        self._cols = {k: dataset.get(k).as_subclass(torch.Tensor) for k in dict.fromkeys(keys)}
        # numpy view of the image memory map: np.take gathers rows without torch's
        # intra-op threading (robust on a busy CPU) and mirrors them in the same buffer.
        self._pixels_np = self._cols["pixels"].numpy()
        done = self._cols["done"].clone()
        done[-1] = True  # the last row has no successor
        self._has_next = ~done

    # -------------------------------------------------------------- indices
    def transition_rows(self) -> torch.Tensor:
        """Rows t whose transition (t, t + 1) exists (``done[t]`` False), int64."""
        return self._has_next.nonzero().squeeze(-1)

    @staticmethod
    def virtual_index(rows: torch.Tensor, flipped: bool | torch.Tensor = False) -> torch.Tensor:
        """Virtual index ``2 * row + flipped`` of a (possibly mirrored) transition."""
        return rows.long() * 2 + torch.as_tensor(flipped, dtype=torch.long)

    def _check_vindex(self, vindex: torch.Tensor) -> None:
        rows = vindex >> 1
        if vindex.dtype not in (torch.int64, torch.int32) or vindex.ndim != 1:
            raise ValueError(f"OfflineReplay: virtual indices must be a 1-D integer tensor, got {vindex.dtype} {tuple(vindex.shape)}")
        if (vindex < 0).any() or (rows >= self.n_rows).any():
            raise ValueError(f"OfflineReplay: virtual index out of range for a dataset of {self.n_rows} rows")
        if not self._has_next[rows].all():
            bad = int(rows[~self._has_next[rows]][0])
            raise ValueError(f"OfflineReplay: row {bad} has done=True (or is the last row): it starts no transition")
        if not self.flip and (vindex & 1).any():
            raise ValueError("OfflineReplay: flipped virtual indices given but flip=False")

    # --------------------------------------------------------------- gather
    def gather(self, vindex: torch.Tensor, *, with_next: bool = True) -> TensorDict:
        """Builds the transitions of the given virtual indices from the dataset.

        Returns a TensorDict [B] with ``pixels``, ``speed`` (B, 1), ``last_action``,
        ``action``, ``vindex`` and, with ``with_next``, ``("next", pixels | speed |
        last_action | cumulant | terminated | done)``. Flipped indices are mirrored.
        """
        vindex = vindex.long()
        rows = vindex >> 1
        n = rows.numel()
        c = self._cols
        take = torch.cat([rows, rows + 1]) if with_next else rows
        flipped = (vindex & 1).bool() if self.flip else torch.zeros(n, dtype=torch.bool)
        pixels = np.take(self._pixels_np, take.numpy(), axis=0)
        if flipped.any():
            _mirror_rows_(pixels, np.flatnonzero(np.tile(flipped.numpy(), 2 if with_next else 1)))
        pixels = torch.from_numpy(pixels)
        speed = c["speed"][take].unsqueeze(-1)
        last_action = c["last_action"][take]
        now = {"pixels": pixels[:n], "speed": speed[:n], "last_action": last_action[:n], "action": c["action"][rows]}
        nxt = None
        if with_next:
            rows1 = rows + 1
            nxt = {
                "pixels": pixels[n:],
                "speed": speed[n:],
                "last_action": last_action[n:],
                "cumulant": torch.stack([c[k][rows1] for k in self.cumulant_keys], dim=-1),
            }
        if flipped.any():  # pixels were mirrored above
            flip_tensors_(now, flipped, skip=("pixels",))
            if nxt is not None:
                flip_tensors_(nxt, flipped, skip=("pixels",))
        now["vindex"] = vindex
        if nxt is not None:
            zeros = torch.zeros(n, 1, dtype=torch.bool)
            nxt["terminated"] = zeros
            nxt["done"] = zeros
            now["next"] = TensorDict(nxt, batch_size=[n])
        return TensorDict(now, batch_size=[n])

    # --------------------------------------------------------------- extend
    def extend(self, vindex: torch.Tensor, rho: torch.Tensor | None = None) -> torch.Tensor:
        """Pushes transitions (virtual indices, oldest first) into the FIFO buffer.

        rho is computed by ``importance`` on the transitions as they are now (Algorithm 2,
        lines 8-10), unless given explicitly. Returns the storage slots written.
        """
        vindex = torch.as_tensor(vindex).long().reshape(-1)
        self._check_vindex(vindex)
        if rho is None:
            if self.importance is None:
                raise ValueError("OfflineReplay.extend: no ImportanceRatio configured, pass rho explicitly")
            rho = self.importance.compute_rho(self.gather(vindex, with_next=False))
        rho = torch.as_tensor(rho, dtype=torch.float32).reshape(-1)
        if rho.shape != vindex.shape:
            raise ValueError(f"OfflineReplay.extend: rho has shape {tuple(rho.shape)}, expected {tuple(vindex.shape)}")
        if not torch.isfinite(rho).all() or (rho < 0).any():
            raise ValueError("OfflineReplay.extend: rho must be finite and >= 0")
        return self.buffer.extend(TensorDict({"vindex": vindex, self.rho_key: rho}, [vindex.numel()]))

    # --------------------------------------------------------------- sample
    def sample(self, batch_size: int, mode: str = "rho", *, with_next: bool = True) -> TensorDict:
        """Draws a batch: ``mode="rho"`` with probability rho_i / sum_j rho_j, or uniformly.

        The batch carries the gathered transitions plus ``rho`` and the storage slot
        ``index``.
        """
        index = self._sample_index(batch_size, mode)
        # LazyTensorStorage keeps its content in a TensorDict; indexing its two columns
        # directly skips building a TensorDict per batch.
        columns = getattr(self.buffer.storage, "_storage", None)
        if not isinstance(columns, TensorDictBase):
            columns = self.buffer.storage[index]
            index_cols = slice(None)
        else:
            index_cols = index
        out = self.gather(columns.get("vindex")[index_cols], with_next=with_next)
        out.set(self.rho_key, columns.get(self.rho_key)[index_cols])
        out.set("index", index)
        return out

    def stored(self) -> TensorDict:
        """The current content (``vindex``, ``rho``) in storage order (a view)."""
        return self.buffer.storage[: len(self.buffer)]

    @torch.no_grad()
    def refresh_rho(self, importance: ImportanceRatio | None = None, chunk_size: int = 4096) -> None:
        """Recomputes every stored rho with the (newer) discriminator and updates priorities.

        Not part of the paper (which keeps rho from write time); off by default in the
        trainer (``refresh_every=0``).
        """
        importance = importance or self.importance
        if importance is None:
            raise ValueError("OfflineReplay.refresh_rho: no ImportanceRatio available")
        n = len(self.buffer)
        for start in range(0, n, chunk_size):
            index = torch.arange(start, min(n, start + chunk_size))
            vindex = self.buffer.storage[index].get("vindex")
            rho = importance.compute_rho(self.gather(vindex, with_next=False))
            _write_rho(self.buffer, index, rho, self.rho_key)


def _mirror_rows_(pixels: np.ndarray, rows: np.ndarray) -> None:
    """Mirrors ``pixels[rows]`` left-right in place (last axis = image width).

    With a row width that is a multiple of 8 bytes, the reversal runs on 64-bit words
    (reverse the word order, then byte-swap each word): 8x fewer strided element copies.
    """
    if pixels.dtype == np.uint8 and pixels.shape[-1] % 8 == 0 and pixels.flags.c_contiguous:
        words = pixels.view(np.uint64)
        sub = words[rows]
        sub.byteswap(inplace=True)
        words[rows] = sub[..., ::-1]
    else:
        pixels[rows] = pixels[rows, ..., ::-1]


def _write_rho(buffer: TensorDictReplayBuffer, index: torch.Tensor, rho: torch.Tensor, rho_key: str) -> None:
    """Overwrites stored rho at storage slots ``index`` and their sampling priorities."""
    buffer.storage._storage.get(rho_key)[index] = rho.to(torch.float32)
    buffer.update_priority(index, rho)


class TransitionReplay(_ReplayBase):
    """FIFO replay of whole transitions with rho-proportional sampling (online learning).

    Args:
        capacity (int): buffer capacity.

    Keyword Args:
        importance (ImportanceRatio, optional): attached at write time (``invert=True``), so
            ``extend`` computes rho with the current discriminator; without it, extended data
            must carry ``rho``.
        generator (torch.Generator, optional): sampling RNG.
    """

    def __init__(self, capacity: int, *, importance: ImportanceRatio | None = None, generator: torch.Generator | None = None) -> None:
        super().__init__(capacity, generator)
        self.importance = importance
        if importance is not None:
            importance.attach(self.buffer)

    def extend(self, transitions: TensorDictBase) -> torch.Tensor:
        """Stores a batch of transitions (TorchRL layout, with a ``"next"`` entry)."""
        if transitions.ndim != 1:
            transitions = transitions.reshape(-1)
        if self.importance is None and self.rho_key not in transitions.keys():
            raise ValueError("TransitionReplay.extend: no ImportanceRatio configured and the data carry no 'rho'")
        return self.buffer.extend(transitions)

    def sample(self, batch_size: int, mode: str = "rho", *, with_next: bool = True) -> TensorDict:
        """Draws a batch with probability proportional to rho, or uniformly."""
        index = self._sample_index(batch_size, mode)
        out = self.buffer.storage[index]
        if not with_next:
            out = out.exclude("next")
        out.set("index", index)
        return out

    @torch.no_grad()
    def refresh_rho(self, importance: ImportanceRatio | None = None, chunk_size: int = 4096) -> None:
        """Recomputes every stored rho with the current discriminator (not in the paper)."""
        importance = importance or self.importance
        if importance is None:
            raise ValueError("TransitionReplay.refresh_rho: no ImportanceRatio available")
        n = len(self.buffer)
        for start in range(0, n, chunk_size):
            index = torch.arange(start, min(n, start + chunk_size))
            rho = importance.compute_rho(self.buffer.storage[index])
            _write_rho(self.buffer, index, rho, self.rho_key)
