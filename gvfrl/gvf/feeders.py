"""Feeders: where the GVF trainer's transitions come from.

A feeder has ``next_chunk()`` (the next batch of items for the replay buffer's ``extend``,
or ``None`` when exhausted), ``state_dict()`` and ``load_state_dict()``.

* :class:`OfflineFeeder` (Algorithm 2): reads the processed dataset in order, bag after bag,
  the bag order drawn at random from a seed (one permutation per pass over the data), and
  yields virtual indices for :class:`gvfrl.data.OfflineReplay` (``2 t`` and, with flip,
  ``2 t + 1`` right after it).
* :class:`OnlineFeeder` (Algorithm 1): wraps any iterable (or zero-argument callable
  returning one) of transition TensorDicts, e.g. a ``torchrl.collectors.Collector``, for
  :class:`gvfrl.data.TransitionReplay`.
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np
import torch
from tensordict import TensorDictBase

__all__ = ["OfflineFeeder", "OnlineFeeder"]


class OfflineFeeder:
    """Yields the dataset's transitions as virtual indices, bag by bag in a seeded order.

    Args:
        dataset (TensorDict): the processed dataset (needs ``bag_id`` and ``done``).

    Keyword Args:
        seed (int): seed of the bag order; pass p of the data uses ``rng([seed, p])``.
        flip (bool): also yield the mirrored copy ``2 t + 1`` of every transition.
        chunk_size (int): items per chunk.
        cycle (bool): start a new pass (new bag order) when the data are exhausted
            (choice: the paper's 5M updates exceed one pass over 1.5M frames). With
            ``cycle=False``, ``next_chunk`` returns None at the end.
    """

    def __init__(
        self,
        dataset: TensorDictBase,
        *,
        seed: int = 0,
        flip: bool = True,
        chunk_size: int = 128,
        cycle: bool = True,
    ) -> None:
        for key in ("bag_id", "done"):
            if key not in dataset.keys():
                raise ValueError(f"OfflineFeeder: dataset field {key!r} is missing")
        if chunk_size < 1:
            raise ValueError(f"OfflineFeeder: chunk_size must be >= 1, got {chunk_size}")
        bag_id = dataset.get("bag_id").as_subclass(torch.Tensor).numpy()
        has_next = ~dataset.get("done").as_subclass(torch.Tensor).numpy().astype(bool)
        has_next[-1] = False
        self._bags = np.unique(bag_id)
        self._bag_rows = {int(b): np.flatnonzero((bag_id == b) & has_next) for b in self._bags}
        self.n_transitions = int(has_next.sum())
        if self.n_transitions == 0:
            raise ValueError("OfflineFeeder: the dataset holds no transition (every row has done=True)")
        self.seed, self.flip, self.chunk_size, self.cycle = int(seed), bool(flip), int(chunk_size), bool(cycle)
        #: items of one pass over the data (transitions, twice with the flip)
        self.n_items = self.n_transitions * (2 if self.flip else 1)
        self.epoch = 0
        self.position = 0
        self._order = self._make_order(0)

    def bag_order(self, epoch: int) -> list[int]:
        """The bag ids in the order pass ``epoch`` reads them."""
        rng = np.random.default_rng([self.seed, epoch])
        return [int(b) for b in rng.permutation(self._bags)]

    def bag_items(self, bag: int) -> int:
        """Items bag ``bag`` yields in one pass (its transitions, twice with the flip)."""
        return len(self._bag_rows[int(bag)]) * (2 if self.flip else 1)

    def _make_order(self, epoch: int) -> torch.Tensor:
        rows = np.concatenate([self._bag_rows[b] for b in self.bag_order(epoch)]).astype(np.int64)
        if self.flip:
            vindex = np.stack([2 * rows, 2 * rows + 1], axis=1).reshape(-1)
        else:
            vindex = 2 * rows
        return torch.from_numpy(vindex)

    def __len__(self) -> int:
        """Items per pass (transitions, doubled with flip)."""
        return self._order.numel()

    def next_chunk(self) -> torch.Tensor | None:
        """The next ``chunk_size`` virtual indices (fewer at the end of a pass), or None."""
        if self.position >= self._order.numel():
            if not self.cycle:
                return None
            self.epoch += 1
            self.position = 0
            self._order = self._make_order(self.epoch)
        chunk = self._order[self.position : self.position + self.chunk_size]
        self.position += chunk.numel()
        return chunk

    def state_dict(self) -> dict:
        """Feeder position: pass number and offset within the pass."""
        return {"epoch": self.epoch, "position": self.position, "seed": self.seed}

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict` (same dataset and seed)."""
        if state["seed"] != self.seed:
            raise ValueError(f"OfflineFeeder.load_state_dict: checkpoint seed {state['seed']} != feeder seed {self.seed}")
        self.epoch, self.position = int(state["epoch"]), int(state["position"])
        self._order = self._make_order(self.epoch)


class OnlineFeeder:
    """Chunks of transitions from an iterable of TensorDicts (e.g. a TorchRL collector).

    Args:
        source: an iterable of transition TensorDicts, or a zero-argument callable returning
            one. Each item is flattened to one batch dimension.

    A live environment cannot be rewound: a resumed run continues from a fresh source;
    only the number of chunks consumed is checkpointed.
    """

    def __init__(self, source: Iterable[TensorDictBase] | Callable[[], Iterable[TensorDictBase]]) -> None:
        if callable(source) and not hasattr(source, "__iter__"):
            source = source()
        self._iter = iter(source)
        self.n_chunks = 0

    def next_chunk(self) -> TensorDictBase | None:
        """The next batch of transitions, or None when the source is exhausted."""
        try:
            item = next(self._iter)
        except StopIteration:
            return None
        self.n_chunks += 1
        return item.reshape(-1)

    def state_dict(self) -> dict:
        """Number of chunks consumed."""
        return {"n_chunks": self.n_chunks}

    def load_state_dict(self, state: dict) -> None:
        """Restores the chunk counter (the source itself is not rewound)."""
        self.n_chunks = int(state["n_chunks"])
