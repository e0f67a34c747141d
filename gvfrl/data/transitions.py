"""The dataset's transitions by virtual index: the one gather of the offline learners.

:class:`DatasetTransitions` is the processed, memory-mapped dataset (docs/conventions.md, "The
processed dataset") seen as transitions: the transition at row t is (row t, action[t], row
t + 1) with cumulant [alpha[t+1], beta[t+1]]; it exists where ``done[t]`` is False. Each has
two *virtual indices*, ``2 t`` (as recorded) and ``2 t + 1`` (mirrored, :mod:`gvfrl.data.flip`).
:meth:`DatasetTransitions.gather` builds a batch of them. The replay buffer
(:class:`~gvfrl.data.OfflineReplay`), the psi table of GVF-BCQ and E2E-BCQ's image sampler
all gather through it.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from .dataset import EXPECTED
from .flip import NEGATED_KEYS, STEER_KEYS
from .frames import ONE_FRAME, check_frame_lags, lagged_rows, segment_starts

__all__ = ["DatasetTransitions", "check_dataset", "DATASET_FIELDS"]

#: Dataset fields the replay needs: (dtype, trailing shape); ``None`` = image (C, H, W). The
#: layout itself is defined once, in :data:`gvfrl.data.dataset.EXPECTED`.
DATASET_FIELDS: dict[str, tuple[torch.dtype, tuple[int, ...] | None]] = {
    k: (getattr(torch, EXPECTED[k][0]), EXPECTED[k][1])
    for k in ("pixels", "speed", "last_action", "action", "alpha", "beta", "done")
}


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
            hint = ""
            if key == "beta_ahead":
                hint = ("; add it with `python -m gvfrl.process out=<dataset> relabel=true "
                        "beta_ahead_m=<m>` (the bags must still be at their recorded paths)")
            raise ValueError(f"dataset field {key!r} is missing (present: {sorted(dataset.keys())}){hint}")
        value = dataset.get(key)
        if value.dtype != dtype:
            raise ValueError(f"dataset field {key!r} has dtype {value.dtype}, expected {dtype}")
        shape = tuple(value.shape[1:])
        if trailing is None:
            if len(shape) != 3:
                raise ValueError(f"dataset field {key!r} has shape {tuple(value.shape)}, expected (N, C, H, W)")
        elif shape != trailing:
            raise ValueError(f"dataset field {key!r} has shape {tuple(value.shape)}, expected (N, {', '.join(map(str, trailing))})")



class DatasetTransitions:
    """A processed dataset's transitions, gathered by virtual index (module docstring).

    Args:
        dataset (TensorDict): the processed dataset, batch size [N] (usually memory-mapped,
            ``TensorDict.load_memmap``), with the fields of :data:`DATASET_FIELDS`.
        cumulant_keys (sequence of str): dataset fields forming the cumulant, in order.
        flip (bool): accept flipped virtual indices (2 t + 1).
        frame_lags (sequence of int): the frames of each state, stacked as image channels
            (:mod:`gvfrl.data.frames`; default ``(0,)``, the row's own frame): ``pixels`` of
            row t hold rows ``t - lag`` of the same segment (its first row where it is shorter).
    """

    def __init__(self, dataset: TensorDictBase, cumulant_keys: Sequence[str] = ("alpha", "beta"),
                 flip: bool = True, frame_lags: Sequence[int] = ONE_FRAME) -> None:
        check_dataset(dataset, cumulant_keys)
        self.frame_lags = check_frame_lags(frame_lags, "frame_lags")
        self.dataset = dataset
        self.cumulant_keys = tuple(cumulant_keys)
        self.flip = flip
        self.n_rows = dataset.shape[0]
        keys = ("pixels", "speed", "last_action", "action", "done", *self.cumulant_keys)
        # Plain tensors over the memory maps: indexing them skips TensorDict overhead.
        self._cols = {k: dataset.get(k).as_subclass(torch.Tensor) for k in dict.fromkeys(keys)}
        # numpy view of the image memory map: np.take gathers rows without torch's
        # intra-op threading (robust on a busy CPU) and mirrors them in the same buffer.
        self._pixels_np = self._cols["pixels"].numpy()
        # the low-dimensional fields packed in one in-memory float32 table (N, 5 + k):
        # speed | last_action (2) | action (2) | cumulant (k): one gather per batch, and the
        # flip is one multiplication by a row of signs (from gvfrl.data.flip's key sets)
        parts = {"speed": self._cols["speed"][:, None], "last_action": self._cols["last_action"],
                 "action": self._cols["action"],
                 "cumulant": torch.stack([self._cols[k] for k in self.cumulant_keys], -1)}
        self._low = torch.cat(list(parts.values()), 1).float().numpy()
        # (t, t + 1) pairs as rows of overlapping read-only views: a transition's two images
        # (and two low-dim rows) are one contiguous copy
        self._pixel_pairs = _pairs_view(self._pixels_np)
        self._low_pairs = _pairs_view(self._low)
        self._low_cols, self._low_sign, start = {}, [], 0
        for key, value in parts.items():
            width = value.shape[1]
            self._low_cols[key] = slice(start, start + width)
            start += width
            signs = [1.0] * width
            if key in NEGATED_KEYS:
                signs = [-1.0] * width
            elif key in STEER_KEYS:
                signs[0] = -1.0
            self._low_sign += signs
        self._low_sign = np.array(self._low_sign, np.float32)
        done = self._cols["done"].clone()
        done[-1] = True  # the last row has no successor
        self._has_next = ~done
        # the first row of each row's segment (frame stacks do not reach across a segment break)
        self._starts = segment_starts(done.numpy()) if self.frame_lags != ONE_FRAME else None

    def column(self, key: str) -> torch.Tensor:
        """A dataset field as a plain tensor over the memory map (row order)."""
        if key not in self._cols:
            self._cols[key] = self.dataset.get(key).as_subclass(torch.Tensor)
        return self._cols[key]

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
        With ``with_next`` the s and s' entries are views of one (B, 2, ...) gather (not
        contiguous in the batch dimension). Flipped indices grouped at the end (as
        :meth:`sample` orders them) are mirrored as one block; any order is accepted.
        """
        return self._gather(vindex.long(), with_next, {})

    def _gather(self, vindex: torch.Tensor, with_next: bool, extra: dict) -> TensorDict:
        vi = vindex.numpy()
        rows = vi >> 1
        n = len(rows)
        low = self._low_pairs[rows] if with_next else np.take(self._low, rows, axis=0)  # (B, [2,] 5 + k)
        if self._starts is not None:  # stacked frames: (B, [2,] L * C, H, W), one gather
            at = np.stack([rows, rows + 1], 1) if with_next else rows
            frames = np.take(self._pixels_np, lagged_rows(at, self.frame_lags, self._starts), axis=0)
            pixels = frames.reshape(*at.shape, -1, *frames.shape[-2:])
        else:  # (B, [2,] C, H, W)
            pixels = self._pixel_pairs[rows] if with_next else np.take(self._pixels_np, rows, axis=0)
        if self.flip:
            flipped = (vi & 1).astype(bool)
            if flipped.any():
                _mirror_rows_(pixels, flipped)
                low[flipped] *= self._low_sign
        col, t = self._low_cols, torch.from_numpy  # numpy views, then tensors: cheaper
        if with_next:
            pix0, low0, pix1, low1 = pixels[:, 0], low[:, 0], pixels[:, 1], low[:, 1]
        else:
            pix0, low0 = pixels, low
        now = {"pixels": t(pix0), "speed": t(low0[:, col["speed"]]),
               "last_action": t(low0[:, col["last_action"]]),
               "action": t(low0[:, col["action"]]), "vindex": vindex, **extra}
        if with_next:
            zeros = torch.zeros(n, 1, dtype=torch.bool)
            nxt = {"pixels": t(pix1), "speed": t(low1[:, col["speed"]]),
                   "last_action": t(low1[:, col["last_action"]]),
                   "cumulant": t(low1[:, col["cumulant"]]), "terminated": zeros, "done": zeros}
            # every value is built here with batch size [n]: skip TensorDict's validation
            now["next"] = TensorDict._new_unsafe(nxt, batch_size=torch.Size([n]))
        return TensorDict._new_unsafe(now, batch_size=torch.Size([n]))


def _pairs_view(array: np.ndarray) -> np.ndarray:
    """Read-only (N - 1, 2, ...) view of ``array`` (N, ...) whose row t is rows (t, t + 1)."""
    return np.lib.stride_tricks.as_strided(
        array, shape=(len(array) - 1, 2) + array.shape[1:],
        strides=(array.strides[0],) + array.strides, writeable=False)


def _mirror_rows_(pixels: np.ndarray, mask: np.ndarray) -> None:
    """Mirrors the images ``pixels[mask]`` (B, ..., W) left-right in place.

    A contiguous run of flipped images is one ``cv2.flip`` over its rows (as a 2-D image);
    scattered ones are gathered, flipped and scattered back.
    """
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return
    width = pixels.shape[-1]
    if idx[-1] - idx[0] + 1 == len(idx) and pixels.flags.c_contiguous:
        block = pixels[idx[0]:idx[-1] + 1].reshape(-1, width)
        cv2.flip(block, 1, dst=block)
    else:
        sub = pixels[idx]
        flat = sub.reshape(-1, width)
        cv2.flip(flat, 1, dst=flat)
        pixels[idx] = sub
