"""Confidence intervals over training seeds, and verdicts on the paper's findings.

Two sources of variation: the training seed (the network a seed produces) and the run (road,
speed, direction, the run's noise). A method's score is the mean over its runs; its interval
comes from a two-level (hierarchical) percentile bootstrap: draw seeds with replacement, then
runs with replacement inside each drawn seed. With one seed it reduces to a bootstrap over runs,
which says nothing about seed-to-seed variation; the reports say how many seeds went in.

With few seeds (3) and one number per seed (a prediction error), the percentile bootstrap has
only a handful of distinct resamples, so :func:`t_interval` (Student t over seeds) is used there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy import stats

__all__ = ["Interval", "t_interval", "paired_t_interval", "hierarchical_bootstrap",
           "bootstrap_difference", "verdict", "equivalence_verdict"]


@dataclass(frozen=True)
class Interval:
    """A point estimate with its two-sided confidence interval [lo, hi] at ``level``."""

    mean: float
    lo: float
    hi: float
    level: float = 0.95
    n: int = 0  # seeds (or values) that went in

    def excludes_zero(self) -> bool:
        return self.lo > 0.0 or self.hi < 0.0

    def fmt(self, spec: str = ".3f") -> str:
        if not np.isfinite(self.lo):
            return f"{self.mean:{spec}}"
        return f"{self.mean:{spec}} [{self.lo:{spec}}, {self.hi:{spec}}]"


def t_interval(values: Sequence[float], level: float = 0.95) -> Interval:
    """Mean of ``values`` with the Student-t interval (one value per seed). One value: no
    interval (lo = hi = nan)."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("t_interval: no values")
    m = float(x.mean())
    if x.size == 1:
        return Interval(m, float("nan"), float("nan"), level, 1)
    half = float(stats.t.ppf(0.5 + level / 2, df=x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return Interval(m, m - half, m + half, level, int(x.size))


def paired_t_interval(a: Sequence[float], b: Sequence[float], level: float = 0.95) -> Interval:
    """Mean of a_i - b_i over pairs (the same seed), with its t interval."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired_t_interval: {a.size} values against {b.size}; pair them by seed")
    return t_interval(a - b, level)


def _resampled_means(groups: Sequence[np.ndarray], n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """``n_boot`` means of a two-level resample: k seeds drawn with replacement, then, for each
    drawn slot independently, that seed's runs drawn with replacement (all runs pooled)."""
    k = len(groups)
    seeds = rng.integers(0, k, size=(n_boot, k))
    # sums[g, b, j]: the sum of an independent resample of group g's runs for slot j of draw b
    sums = np.stack([g[rng.integers(0, g.size, size=(n_boot, k, g.size))].sum(axis=2) for g in groups])
    sizes = np.array([g.size for g in groups], dtype=np.float64)
    b, j = np.arange(n_boot)[:, None], np.arange(k)[None, :]
    return sums[seeds, b, j].sum(axis=1) / sizes[seeds].sum(axis=1)


def _groups(by_seed: Mapping[object, Sequence[float]]) -> list[np.ndarray]:
    groups = [np.asarray(v, dtype=np.float64) for v in by_seed.values() if len(v)]
    if not groups:
        raise ValueError("hierarchical_bootstrap: no runs")
    return groups


def hierarchical_bootstrap(by_seed: Mapping[object, Sequence[float]], level: float = 0.95,
                           n_boot: int = 4000, seed: int = 0) -> Interval:
    """Mean over all runs of all seeds, with the two-level percentile bootstrap interval.

    ``by_seed``: training seed -> the values of its runs (e.g. reward per second of each run).
    """
    groups = _groups(by_seed)
    point = float(np.concatenate(groups).mean())
    means = _resampled_means(groups, n_boot, np.random.default_rng(seed))
    lo, hi = np.quantile(means, [0.5 - level / 2, 0.5 + level / 2])
    return Interval(point, float(lo), float(hi), level, len(groups))


def bootstrap_difference(a: Mapping[object, Sequence[float]], b: Mapping[object, Sequence[float]],
                         level: float = 0.95, n_boot: int = 4000, seed: int = 0) -> Interval:
    """mean(a) - mean(b), each side resampled on its own (two-level), percentile interval."""
    ga, gb = _groups(a), _groups(b)
    rng = np.random.default_rng(seed)
    diff = _resampled_means(ga, n_boot, rng) - _resampled_means(gb, n_boot, rng)
    point = float(np.concatenate(ga).mean() - np.concatenate(gb).mean())
    lo, hi = np.quantile(diff, [0.5 - level / 2, 0.5 + level / 2])
    return Interval(point, float(lo), float(hi), level, min(len(ga), len(gb)))


def verdict(effect: Interval, expected: int) -> str:
    """The paper claims ``effect`` has sign ``expected`` (+1 or -1): "holds" if the interval
    lies on that side of zero, "does not hold" if it lies on the other, else "not settled"."""
    if expected not in (1, -1):
        raise ValueError(f"verdict: expected must be +1 or -1, got {expected!r}")
    if not np.isfinite(effect.lo):
        return "not settled (one seed)"
    if (effect.lo > 0 and expected > 0) or (effect.hi < 0 and expected < 0):
        return "holds"
    if effect.excludes_zero():
        return "does not hold"
    return "not settled"


def equivalence_verdict(effect: Interval, margin: float) -> str:
    """The paper claims no real change (e.g. damaged vs intact markings): "holds" if the whole
    interval lies inside [-margin, margin], "does not hold" if it lies wholly outside, else
    "not settled"."""
    if not np.isfinite(effect.lo):
        return "not settled (one seed)"
    if -margin <= effect.lo and effect.hi <= margin:
        return "holds"
    if effect.lo > margin or effect.hi < -margin:
        return "does not hold"
    return "not settled"
