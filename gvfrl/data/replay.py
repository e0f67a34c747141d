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

from .importance import ImportanceRatio, rho_ess
from .transitions import DATASET_FIELDS, DatasetTransitions, check_dataset

__all__ = ["OfflineReplay", "TransitionReplay", "check_dataset", "DATASET_FIELDS"]

_SAMPLE_MODES = ("rho", "uniform")


def _prioritized_buffer(capacity: int, generator: torch.Generator, rho_key: str,
                        device: torch.device | None = None) -> TensorDictReplayBuffer:
    if capacity < 1:
        raise ValueError(f"replay capacity must be >= 1, got {capacity}")
    # the storage may live on a device; the sum tree is torchrl's CPU one (the PyPI wheel's)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity, device=device if device is not None else "cpu"),
        sampler=PrioritizedSampler(capacity, alpha=1.0, beta=0.0, device="cpu"),
        priority_key=rho_key,
    )
    rb.set_rng(generator)
    return rb


class _ReplayBase:
    """Shared part: a prioritized FIFO buffer with rho as the priority."""

    rho_key = "rho"

    def __init__(self, capacity: int, generator: torch.Generator | None, device=None) -> None:
        self.capacity = int(capacity)
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.buffer = _prioritized_buffer(self.capacity, self.generator, self.rho_key, device)

    def __len__(self) -> int:
        return len(self.buffer)

    @property
    def rho_bar(self) -> float:
        """Mean stored rho over the buffer's current content (Algorithm 1, line 11).

        Read from the sampler's sum tree (the total it draws with), so it is the value the
        rho-proportional batches carry as ``rho_bar``.
        """
        n = len(self.buffer)
        if n == 0:
            raise RuntimeError(f"{type(self).__name__}.rho_bar: the buffer is empty")
        return _rho_total(self.buffer, n, self.rho_key) / n

    def stored_rho(self) -> torch.Tensor:
        """The stored rho of the buffer's current content, in storage order."""
        return self.buffer.storage[: len(self.buffer)].get(self.rho_key)

    @property
    def rho_ess(self) -> float:
        """Effective sample size of the stored rho as a fraction of the buffer (Kish,
        :func:`~gvfrl.data.rho_ess`): how much of the buffer a rho-proportional draw uses."""
        if len(self) == 0:
            raise RuntimeError(f"{type(self).__name__}.rho_ess: the buffer is empty")
        return rho_ess(self.stored_rho())

    def _sample_index(self, batch_size: int, mode: str) -> tuple[torch.Tensor, float | None]:
        """Storage slots of a batch and, for ``mode="rho"``, the mean stored rho (rho_bar)."""
        if mode not in _SAMPLE_MODES:
            raise ValueError(f"sample mode must be one of {_SAMPLE_MODES}, got {mode!r}")
        n = len(self.buffer)
        if n == 0:
            raise RuntimeError(f"{type(self).__name__}.sample: the buffer is empty")
        if mode == "uniform":
            return torch.randint(n, (batch_size,), generator=self.generator), None
        index, total = _draw_proportional(self.buffer, n, batch_size, self.generator, self.rho_key)
        return index, total / n

    def state_dict(self) -> dict:
        """Buffer content (storage, sum tree, FIFO cursor) and the sampling RNG state."""
        return {"buffer": self.buffer.state_dict(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict`."""
        if "buffer" not in state:
            raise ValueError(f"{type(self).__name__}: the checkpoint holds a device-resident replay "
                             "(replay.storage=device); resume with the storage it was written with")
        self.buffer.load_state_dict(state["buffer"])
        self.generator.set_state(state["generator"])
        self.buffer.set_rng(self.generator)


class OfflineReplay(DatasetTransitions, _ReplayBase):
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
        frame_lags (sequence of int): frames stacked as channels (:class:`DatasetTransitions`).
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
        frame_lags: Sequence[int] = (0,),
    ) -> None:
        DatasetTransitions.__init__(self, dataset, cumulant_keys, flip, frame_lags)
        _ReplayBase.__init__(self, capacity, generator)
        self.importance = importance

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

        The batch carries the gathered transitions plus ``rho``, the storage slot ``index``
        and, for ``mode="rho"``, ``rho_bar`` (the buffer's mean rho, from the sampler's total;
        :class:`~gvfrl.objectives.GVFLoss` reads it from there).
        """
        index, rho_bar = self._sample_index(batch_size, mode)
        index = index.numpy()
        # LazyTensorStorage keeps its content in a TensorDict; indexing its two columns
        # (as numpy views) directly skips building a TensorDict per batch.
        columns = getattr(self.buffer.storage, "_storage", None)
        if isinstance(columns, TensorDictBase):
            vindex = columns.get("vindex").numpy()[index]
            rho = columns.get(self.rho_key).numpy()[index]
        else:
            picked = self.buffer.storage[torch.from_numpy(index)]
            vindex, rho = picked.get("vindex").numpy(), picked.get(self.rho_key).numpy()
        if self.flip:
            # the draws are i.i.d.: ordering the batch with the flipped transitions last
            # changes nothing but lets the gather mirror their images as one block
            order = np.argsort(vindex & 1, kind="stable")
            index, vindex, rho = index[order], vindex[order], rho[order]
        t = torch.from_numpy
        extra = {self.rho_key: t(rho), "index": t(index)}
        if rho_bar is not None:  # the buffer's mean rho travels with a rho-drawn batch
            extra["rho_bar"] = torch.full((len(index),), rho_bar, dtype=torch.float32)
        return self._gather(t(vindex), with_next, extra)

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


def _rho_total(buffer: TensorDictReplayBuffer, n: int, rho_key: str) -> float:
    """Sum of the stored rho of slots [0, n): the sampler's sum tree (alpha = 1), else storage."""
    tree = getattr(buffer.sampler, "_sum_tree", None)
    if tree is not None and getattr(buffer.sampler, "device", torch.device("cpu")).type == "cpu":
        return float(tree.query(0, n))
    return float(buffer.storage[:n].get(rho_key).to(torch.float64).sum())


def _draw_proportional(buffer: TensorDictReplayBuffer, n: int, batch_size: int,
                       generator: torch.Generator, rho_key: str = "rho") -> tuple[torch.Tensor, float]:
    """Storage slots drawn with probability priority / sum of priorities, and that sum.

    The same draw as ``PrioritizedSampler.sample`` with alpha = 1 (the same random numbers,
    hence the same slots: tested), without the importance weights it also computes (beta = 0
    makes them all 1) and their min-tree query, which cost more than the draw itself. Falls
    back to the sampler where its sum tree is not the CPU one this relies on.
    """
    sampler = buffer.sampler
    tree = getattr(sampler, "_sum_tree", None)
    if (tree is None or not hasattr(sampler, "_min_tree")
            or getattr(sampler, "device", torch.device("cpu")).type != "cpu"):
        return sampler.sample(buffer.storage, batch_size)[0], _rho_total(buffer, n, rho_key)
    p_sum = tree.query(0, n)
    if p_sum <= 0:
        raise RuntimeError("rho-proportional sampling: every stored rho is 0")
    mass = torch.rand(batch_size, generator=generator).numpy() * p_sum
    index = torch.from_numpy(np.minimum(tree.scan_lower_bound(mass), n - 1))
    if sampler._min_tree.query(0, n) > 0:  # no rho = 0 stored: every slot drawn is valid
        return index, float(p_sum)
    zero = torch.as_tensor(tree[index]) == 0
    while zero.any():  # a draw on a slot boundary next to a rho = 0: step left, as torchrl
        index = torch.where(zero, index - 1, index)
        if (index < 0).any():
            raise RuntimeError("rho-proportional sampling: no slot with rho > 0 found")
        zero = torch.as_tensor(tree[index]) == 0
    return index, float(p_sum)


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
        device (optional): where the stored transitions live (default the CPU); the draw
            uses torchrl's CPU sum tree either way.
    """

    def __init__(self, capacity: int, *, importance: ImportanceRatio | None = None, generator: torch.Generator | None = None,
                 device=None) -> None:
        super().__init__(capacity, generator, device)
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
        """Draws a batch with probability proportional to rho (carrying ``rho_bar``), or uniformly."""
        index, rho_bar = self._sample_index(batch_size, mode)
        out = self.buffer.storage[index]
        if not with_next:
            out = out.exclude("next")
        out.set("index", index)
        if rho_bar is not None:
            out.set("rho_bar", torch.full((len(index),), rho_bar, dtype=torch.float32))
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
