"""Readability: how much of the GVF targets a supervised network reads from the predictor's inputs.

The ceiling of what a GVF can learn from its inputs (issue 26): the predictor's own network
(:class:`gvfrl.modules.networks.GVFNetwork`, the same extractor reading ``pixels``, ``speed``
and ``last_action``) trained by plain regression, no TD and no rho, on targets computed from
the processed dataset (docs/conventions.md, "The processed dataset"):

* ``alpha_t``, ``beta_t``: the labels of the row itself (what its image shows);
* ``<cumulant>@<gamma>``: the discounted return of the *data* (the behavior's, not tau's)
  from the row, ``G_t = s * sum_{k>=0} gamma^k c_{t+1+k}`` with ``c_{t+1}`` the next row's
  label and ``s = 1 - gamma`` when ``scale_cumulant`` (the GVF learner's convention); so
  ``alpha@0`` is the next row's alpha, the target of the GVF's gamma = 0 prediction. A row
  scores a return only if its segment goes on for ``horizon_for([gamma], tol)`` more steps.

Rows: the last ``holdout_fraction`` of every bag of the training dataset is held out (with a
``gap_steps`` gap before it, so that no training row's return reads the held-out labels'
immediate neighbours); every row of the other datasets is scored. The data-size curve trains
one network per fraction on the first ``fraction`` of each bag's training rows (less driving,
not thinned rows, which would keep the neighbours of every row), with the same number of
updates. Scores per road and pooled per scope: Pearson correlation, rank (Spearman)
correlation and MAE (target units: alpha 1, beta rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from scipy.signal import lfilter
from scipy.stats import rankdata

from ..data.frames import lagged_rows, segment_starts
from .gvf_truth import horizon_for

__all__ = [
    "CUMULANTS",
    "target_names",
    "discounted_return",
    "readability_targets",
    "cumulant_targets",
    "split_rows",
    "prefix_rows",
    "score",
    "ReadabilityData",
    "fit_regressor",
    "predict_targets",
]

#: cumulants of the Jackal GVFs (docs/conventions.md: both negate under the flip)
CUMULANTS: tuple[str, ...] = ("alpha", "beta")


def target_names(gammas: Sequence[float], cumulants: Sequence[str] = CUMULANTS) -> list[str]:
    """``[alpha_t, beta_t, alpha@g0, ..., beta@gK]`` (cumulant-major, as phi)."""
    return [f"{c}_t" for c in cumulants] + [f"{c}@{g:g}" for c in cumulants for g in gammas]


def discounted_return(c: np.ndarray, done: np.ndarray, gamma: float, *, scale: bool = True,
                      tol: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """The data's discounted return of cumulant ``c`` from every row, and where it is complete.

    Args:
        c: (N,) the label at each row (rows of a segment contiguous and in time order).
        done: (N,) bool, True on the last row of a segment (its next row is not its successor).
        gamma: continuation in [0, 1).
        scale: multiply by ``1 - gamma`` (the GVF learner's ``scale_cumulant``).
        tol: a row's return is complete (``valid``) if its segment has at least
            ``horizon_for([gamma], tol)`` rows after it (gamma^K <= tol).
    Returns:
        (G, valid): float64 (N,) ``G_t = s * sum_{k>=0} gamma^k c[t+1+k]`` summed up to the
        segment's end (0 on a segment's last row), bool (N,).
    """
    c = np.asarray(c, np.float64)
    done = np.asarray(done, bool)
    if c.shape != done.shape or c.ndim != 1:
        raise ValueError(f"discounted_return: c {c.shape} and done {done.shape} must be equal 1-D shapes")
    s = (1.0 - gamma) if scale else 1.0
    g = np.zeros_like(c)
    remaining = np.zeros(len(c), np.int64)
    ends = np.flatnonzero(done)
    if len(c) and (len(ends) == 0 or ends[-1] != len(c) - 1):
        ends = np.append(ends, len(c) - 1)  # the last row ends a segment
    start = 0
    for end in ends:
        seg = c[start:end + 1]
        if len(seg) > 1:
            # G[t] = s c[t+1] + gamma G[t+1], G[end] = 0: a first-order filter run backwards
            nxt = seg[1:][::-1]
            g[start:end] = s * lfilter([1.0], [1.0, -gamma], nxt)[::-1]
        remaining[start:end + 1] = np.arange(end - start, -1, -1)
        start = end + 1
    return g, remaining >= horizon_for([gamma], tol)


def cumulant_targets(labels, done, gammas: Sequence[float], cumulants: Sequence[str] = CUMULANTS, *,
                     scale: bool = True, tol: float = 1e-3) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Targets (N, T) float32, their validity (N, T) bool and names (:func:`target_names`) of
    the ``cumulants`` (names of ``labels``' (N,) arrays, e.g. a dataset's fields)."""
    missing = [c for c in cumulants if c not in labels]
    if missing:
        raise ValueError(f"readability: cumulants {missing} are not among the labels {sorted(labels)}")
    cols = [np.asarray(labels[c], np.float64) for c in cumulants]
    valid = [np.ones(len(done), bool)] * len(cols)
    for c in list(cols):
        for gamma in gammas:
            g, v = discounted_return(c, done, float(gamma), scale=scale, tol=tol)
            cols.append(g)
            valid.append(v)
    return (np.stack(cols, 1).astype(np.float32), np.stack(valid, 1), target_names(gammas, cumulants))


def readability_targets(alpha, beta, done, gammas: Sequence[float], *, scale: bool = True,
                        tol: float = 1e-3) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """:func:`cumulant_targets` of the cumulants alpha and beta."""
    return cumulant_targets({"alpha": alpha, "beta": beta}, done, gammas, CUMULANTS, scale=scale, tol=tol)


def split_rows(bag_id: np.ndarray, holdout_fraction: float, gap_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Training and held-out row indices: the last ``holdout_fraction`` of each bag's rows is
    held out, the ``gap_steps`` rows before it are left out, the rest trains."""
    if not 0.0 < holdout_fraction < 1.0:
        raise ValueError(f"holdout_fraction must lie in (0, 1), got {holdout_fraction}")
    if gap_steps < 0:
        raise ValueError(f"gap_steps must be >= 0, got {gap_steps}")
    bag_id = np.asarray(bag_id)
    train, held = [], []
    for b in np.unique(bag_id):
        rows = np.flatnonzero(bag_id == b)  # contiguous, in time order
        n_held = max(1, int(round(holdout_fraction * len(rows))))
        cut = len(rows) - n_held
        held.append(rows[cut:])
        train.append(rows[:max(0, cut - gap_steps)])
    return np.concatenate(train), np.concatenate(held)


def prefix_rows(rows: np.ndarray, bag_id: np.ndarray, fraction: float) -> np.ndarray:
    """The first ``fraction`` (rounded up, at least one) of each bag's rows among ``rows``
    (sorted), i.e. less driving time per bag."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"every data fraction must lie in (0, 1], got {fraction}")
    rows = np.sort(np.asarray(rows))
    bags = np.asarray(bag_id)[rows]
    out = []
    for b in np.unique(bags):
        r = rows[bags == b]
        out.append(r[:max(1, math.ceil(fraction * len(r)))])
    return np.concatenate(out) if out else rows[:0]


#: the share of scored rows, farthest from the truth's mean, that ``tail_*`` scores
TAIL_SHARE = 0.1


def score(pred: np.ndarray, true: np.ndarray) -> dict:
    """n, Pearson corr, rank corr (Spearman, ties averaged), MAE, the truth's std and how the
    predictions treat the extreme truths:

    * ``slope``: the least-squares slope of the prediction on the truth, cov(p, t) / var(t):
      1 for predictions on the truth's scale, below 1 for predictions shrunk toward the mean
      (a regressor that cannot tell the large values apart);
    * ``tail_mae`` and ``tail_shrink``: over the :data:`TAIL_SHARE` of rows whose truth is
      farthest from its mean (a road angle at a tight corner), the MAE and the mean shortfall
      toward the mean, ``mean(sign(t - m) * (t - p))`` with m the truth's mean (> 0: too
      small in magnitude; the prediction's error where the corners are).

    The correlations and the slope are None when either side is constant or fewer than 3 rows
    are scored; the tail scores when fewer than 10 rows are."""
    p, t = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    out = {"n": int(len(t)), "corr": None, "rank_corr": None,
           "mae": float(np.abs(p - t).mean()) if len(t) else None,
           "true_std": float(t.std()) if len(t) else None, "slope": None,
           "tail_mae": None, "tail_shrink": None}
    if len(t) >= 3 and p.std() > 1e-12 and t.std() > 1e-12:
        out["corr"] = float(np.corrcoef(p, t)[0, 1])
        out["slope"] = float(((p - p.mean()) * (t - t.mean())).mean() / t.var())
        rp, rt = rankdata(p), rankdata(t)
        if rp.std() > 0 and rt.std() > 0:
            out["rank_corr"] = float(np.corrcoef(rp, rt)[0, 1])
    if len(t) >= 10:
        dev = t - t.mean()
        tail = np.argsort(-np.abs(dev), kind="stable")[:max(int(round(TAIL_SHARE * len(t))), 1)]
        out["tail_mae"] = float(np.abs(p[tail] - t[tail]).mean())
        out["tail_shrink"] = float((np.sign(dev[tail]) * (t[tail] - p[tail])).mean())
    return out


@dataclass
class ReadabilityData:
    """The predictor's inputs and the targets of some rows (in memory).

    pixels uint8 (N, 1, H, W); speed float32 (N, 1); last_action float32 (N, 2); targets
    float32 (N, T); valid bool (N, T); road (N,) road names; bag_id (N,) int (a segment: rows
    contiguous and in time order); speed_scale: the factor the network multiplies the speed
    by (1 for the Jackal's m/s, as its GVF; 1 / max_speed_kmh for the TORCS-like km/h, as
    GVF-DDPG's predictor).
    """

    pixels: torch.Tensor
    speed: torch.Tensor
    last_action: torch.Tensor
    targets: torch.Tensor
    valid: torch.Tensor
    road: np.ndarray
    bag_id: np.ndarray
    speed_scale: float = 1.0

    @classmethod
    def from_dataset(cls, td, meta: dict, gammas: Sequence[float], *, cumulants: Sequence[str] = CUMULANTS,
                     scale: bool = True, tol: float = 1e-3) -> "ReadabilityData":
        """From a processed dataset (:func:`gvfrl.data.dataset.open_dataset`); the targets are
        those of the dataset fields ``cumulants``."""
        done = td["done"].numpy()
        missing = [c for c in cumulants if c not in td.keys()]
        if missing:
            hint = (" (add beta_ahead with `python -m gvfrl.process out=<dataset> relabel=true beta_ahead_m=<m>`)"
                    if "beta_ahead" in missing else "")
            raise ValueError(f"readability.cumulants: the dataset has no field(s) {missing}{hint}")
        targets, valid, _ = cumulant_targets({c: td[c].numpy() for c in cumulants}, done, gammas,
                                             cumulants, scale=scale, tol=tol)
        road_id = td["road_id"].numpy()
        names = [r["name"] for r in meta.get("roads", [])]
        names += [f"road_{i}" for i in range(len(names), int(road_id.max(initial=-1)) + 1)]
        return cls(pixels=torch.from_numpy(np.ascontiguousarray(td["pixels"].numpy())),
                   speed=td["speed"].as_subclass(torch.Tensor).reshape(-1, 1).clone(),
                   last_action=td["last_action"].as_subclass(torch.Tensor).clone(),
                   targets=torch.from_numpy(targets), valid=torch.from_numpy(valid),
                   road=np.asarray(names, dtype=object)[road_id], bag_id=td["bag_id"].numpy().astype(np.int64))

    def __len__(self) -> int:
        return len(self.targets)

    def segment_start(self) -> np.ndarray:
        """(N,) index of the first row of each row's segment (``bag_id``'s contiguous runs);
        computed once (every batch of a frame-lagged regressor reads it)."""
        if getattr(self, "_starts", None) is None or len(self._starts) != len(self.bag_id):
            b = np.asarray(self.bag_id)
            self._starts = segment_starts(np.r_[b[1:] != b[:-1], True] if len(b) else np.zeros(0, bool))
        return self._starts

    def frames(self, rows, frame_lags: Sequence[int] = (0,)) -> torch.Tensor:
        """Images of ``rows`` (len(rows), len(frame_lags), H, W): channel k is the frame
        ``frame_lags[k]`` rows (10 Hz steps) earlier in the same segment, or the segment's
        first frame where the segment is shorter (:mod:`gvfrl.data.frames`). ``frame_lags=(0,)``
        is one frame."""
        rows = np.asarray(rows, np.int64)
        if tuple(int(h) for h in frame_lags) == (0,):
            return self.pixels[torch.from_numpy(rows)]
        idx = torch.from_numpy(lagged_rows(rows, frame_lags, self.segment_start()))
        return torch.cat([self.pixels[idx[:, k]] for k in range(idx.shape[1])], dim=1)


def _flip_batch(pixels, last_action, targets, mask):
    """The paper's flip on the rows of ``mask``: image mirrored, last steering and every
    target negated (alpha and beta and their returns change sign under the mirror)."""
    pixels = torch.where(mask[:, None, None, None], pixels.flip(-1), pixels)
    last_action = last_action.clone()
    last_action[mask, 0] = -last_action[mask, 0]
    targets = torch.where(mask[:, None], -targets, targets)
    return pixels, last_action, targets


def _network(data: ReadabilityData, n_out: int, light: bool, in_channels: int = 1) -> torch.nn.Module:
    """The GVF predictor's network for ``data``'s images: the Jackal GVF's (speed as is) or,
    with a ``speed_scale``, GVF-DDPG's (speed normalised inside, as its predictor);
    ``in_channels`` stacked frames (``frame_lags``)."""
    from ..modules.networks import LIGHT_CHANNELS, PAPER_CHANNELS, GVFNetwork, ImageStateEncoder
    h, w = (int(v) for v in data.pixels.shape[-2:])
    enc = ImageStateEncoder(h, w, channels=LIGHT_CHANNELS if light else PAPER_CHANNELS,
                            in_channels=in_channels, channels_last=True)
    net = GVFNetwork(enc, n_out)
    if data.speed_scale != 1.0:
        from ..agents.ddpg_networks import SpeedScaled
        net = SpeedScaled(net, data.speed_scale)
    return net


def fit_regressor(data: ReadabilityData, rows: np.ndarray, *, steps: int, batch_size: int, lr: float,
                  light: bool, flip: bool, seed: int, progress: bool = False, desc: str = "readability",
                  frame_lags: Sequence[int] = (0,)):
    """Train the predictor's network on ``rows`` by masked MSE of the standardised targets.

    ``frame_lags``: the frames stacked as input channels (:meth:`ReadabilityData.frames`; the
    flip mirrors all of them).

    Each target is standardised by its mean and std over the training rows (every target
    weighs the same in the loss; with the flip the mean is 0 by symmetry and is taken as 0).
    Returns ``(network, mean, std)``; predictions are ``network(...) * std + mean``.
    """
    from tqdm.auto import tqdm

    if len(rows) == 0:
        raise ValueError("readability: no training rows (a smaller holdout_fraction or gap_steps?)")
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    n_t = data.targets.shape[1]
    net = _network(data, n_t, light, in_channels=len(frame_lags))
    net.frame_lags = tuple(int(h) for h in frame_lags)
    tgt, val = data.targets[rows], data.valid[rows]
    mean = torch.zeros(n_t)
    std = torch.ones(n_t)
    for j in range(n_t):
        v = tgt[val[:, j], j]
        if len(v):
            mean[j] = 0.0 if flip else v.mean()
            sd = (v - mean[j]).pow(2).mean().sqrt() if flip else v.std(unbiased=False)
            std[j] = sd if sd > 1e-8 else 1.0
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    rows_t = torch.as_tensor(rows)
    for _ in tqdm(range(steps), desc=desc, disable=not progress, leave=False):
        i = rows_t[torch.randint(len(rows_t), (batch_size,), generator=gen)]
        pix, last, y = data.frames(i, frame_lags), data.last_action[i], data.targets[i]
        if flip:
            pix, last, y = _flip_batch(pix, last, y, torch.rand(batch_size, generator=gen) < 0.5)
        m = data.valid[i].float()
        z = net(pix, data.speed[i], last)  # standardised units
        loss = (((z - (y - mean) / std) ** 2) * m).sum() / m.sum().clamp_min(1.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return net.eval(), mean, std


@torch.no_grad()
def predict_targets(net, mean, std, data: ReadabilityData, rows: np.ndarray, batch: int = 512) -> np.ndarray:
    """Predictions (len(rows), T) in target units of a :func:`fit_regressor` network (with
    the frame history it was trained with)."""
    out = []
    frame_lags = getattr(net, "frame_lags", (0,))
    for k in range(0, len(rows), batch):
        i = torch.as_tensor(rows[k:k + batch])
        out.append((net(data.frames(i, frame_lags), data.speed[i], data.last_action[i]) * std + mean).numpy())
    return np.concatenate(out, 0) if out else np.zeros((0, data.targets.shape[1]), np.float32)
