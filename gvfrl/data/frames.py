"""Frame lags: the frames a network sees, stacked as image channels.

``frame_lags`` lists lags in control steps (10 Hz rows of the dataset, or env steps in closed
loop): ``(0,)`` is the current frame alone (the paper's input); ``(0, 10)`` adds the frame 1 s
earlier as a second channel. Where the segment (a dataset segment between ``done`` rows, or a
run since ``reset``) is shorter than a lag, its first frame stands in, so that offline rows and
closed-loop steps see the same thing at the start of a run. Channel k holds lag
``frame_lags[k]``; a mirrored row mirrors every channel.

One rule, two forms: :func:`lagged_rows` (dataset rows, used by
:class:`gvfrl.data.DatasetTransitions` and the readability instrument) and :class:`FrameStack`
(a stream of frames: closed-loop policies and the prediction check's laps).
"""

from __future__ import annotations

from collections import deque
from typing import Sequence

import numpy as np

__all__ = ["ONE_FRAME", "check_frame_lags", "segment_starts", "lagged_rows", "FrameStack"]

#: the paper's input: the current frame only.
ONE_FRAME: tuple[int, ...] = (0,)


def check_frame_lags(lags: Sequence[int], where: str = "frame_lags") -> tuple[int, ...]:
    """``lags`` as a tuple of ints; raises ValueError naming ``where`` unless they are distinct
    whole numbers >= 0 (at least one)."""
    try:
        values = [float(v) for v in lags]
    except (TypeError, ValueError):
        raise ValueError(f"{where} = {lags!r}: need a list of whole numbers of steps >= 0, e.g. [0] or [0, 10]") from None
    if not values or any(v != int(v) or v < 0 for v in values) or len(set(values)) != len(values):
        raise ValueError(f"{where} = {list(lags)!r}: need distinct whole numbers of steps >= 0, e.g. [0] or [0, 10]")
    return tuple(int(v) for v in values)


def segment_starts(done: np.ndarray) -> np.ndarray:
    """(N,) int64: the first row of each row's segment, where a segment ends at a ``done`` row."""
    done = np.asarray(done, bool).reshape(-1)
    first = np.r_[True, done[:-1]] if len(done) else np.zeros(0, bool)
    return np.maximum.accumulate(np.where(first, np.arange(len(done)), 0)).astype(np.int64)


def lagged_rows(rows: np.ndarray, lags: Sequence[int], starts: np.ndarray) -> np.ndarray:
    """(*rows.shape, len(lags)) int64: row ``r - lag`` for each lag, not before ``starts[r]``."""
    rows = np.asarray(rows, np.int64)
    lag = np.asarray(lags, np.int64)
    return np.maximum(rows[..., None] - lag, np.asarray(starts)[rows][..., None])


class FrameStack:
    """The frames of ``lags`` from a stream of observations (module docstring).

    ``reset()`` at a run start; ``push(frame)`` with each new frame (C, H, W) returns the stack
    (len(lags) * C, H, W), channel block k the frame ``lags[k]`` steps back (the run's first
    frame while the run is shorter).
    """

    def __init__(self, lags: Sequence[int]):
        self.lags = check_frame_lags(lags)
        self._frames: deque = deque(maxlen=max(self.lags) + 1)

    def reset(self) -> None:
        self._frames.clear()

    def push(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.ndim != 3:
            raise ValueError(f"FrameStack: a frame is (C, H, W), got shape {frame.shape}")
        self._frames.append(frame)
        n = len(self._frames)
        return np.concatenate([self._frames[max(n - 1 - k, 0)] for k in self.lags], 0)
