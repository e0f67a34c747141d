"""Figures of the prediction check (matplotlib, Agg backend, PNG).

* :func:`lap_figure`: predicted phi and the Monte Carlo truth (+- 2 standard errors) along one
  lap, one panel per prediction (rows: cumulants, columns: gammas).
* :func:`scatter_figure`: predicted against true for every state, one panel per prediction,
  coloured by road group (train, test, test-D), with the identity line.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["lap_figure", "scatter_figure", "GROUP_COLORS"]

GROUP_COLORS = {"train": "C0", "test": "C1", "test-D": "C3"}
_UNITS = {"alpha": "α", "beta": "β (rad)", "beta_ahead": "β ahead (rad)"}


def _grid(names):
    cumulants = list(dict.fromkeys(n.split("@")[0] for n in names))
    n_g = len(names) // len(cumulants)
    return cumulants, n_g


def lap_figure(lap, truth, pred: np.ndarray, names: list[str], path, group: str = "") -> Path:
    """Predicted vs true along ``lap`` (x axis: time along the lap, s)."""
    path = Path(path)
    cumulants, n_g = _grid(names)
    fig, axes = plt.subplots(len(cumulants), n_g, figsize=(3.4 * n_g, 2.5 * len(cumulants) + 0.5),
                             squeeze=False, sharex=True)
    for j, name in enumerate(names):
        ax = axes[j // n_g, j % n_g]
        m, se = truth.mean[:, j], np.nan_to_num(truth.se[:, j])
        ax.fill_between(lap.t, m - 2 * se, m + 2 * se, color="k", alpha=0.15, lw=0)
        ax.plot(lap.t, m, "k-", lw=1.2, label="true (MC)")
        ax.plot(lap.t, pred[:, j], "-", color=GROUP_COLORS.get(group, "C0"), lw=1.2,
                label="predicted")
        mae = float(np.abs(pred[:, j] - m).mean())
        ax.set_title(f"{name}   MAE {mae:.3f}", fontsize=9)
        if j % n_g == 0:
            ax.set_ylabel(_UNITS.get(name.split("@")[0], name.split("@")[0]))
        if j // n_g == len(cumulants) - 1:
            ax.set_xlabel("t along the lap (s)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(f"{lap.road} {lap.direction.upper()} ({group}): predicted phi vs Monte Carlo GVF",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def scatter_figure(groups: list[tuple[str, np.ndarray, np.ndarray]], names: list[str],
                   path) -> Path:
    """Predicted (y) against true (x); ``groups`` are (group, true (S, n_phi), pred (S, n_phi))."""
    path = Path(path)
    cumulants, n_g = _grid(names)
    fig, axes = plt.subplots(len(cumulants), n_g, figsize=(3.0 * n_g, 3.0 * len(cumulants) + 0.4),
                             squeeze=False)
    for j, name in enumerate(names):
        ax = axes[j // n_g, j % n_g]
        seen = set()
        for group, true, pred in groups:
            ax.scatter(true[:, j], pred[:, j], s=5, alpha=0.5, color=GROUP_COLORS.get(group, "C2"),
                       label=None if group in seen else group)
            seen.add(group)
        lo = min(min(float(t[:, j].min()), float(p[:, j].min())) for _, t, p in groups)
        hi = max(max(float(t[:, j].max()), float(p[:, j].max())) for _, t, p in groups)
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("true (MC)", fontsize=8)
        ax.set_ylabel("predicted", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, markerscale=2)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
