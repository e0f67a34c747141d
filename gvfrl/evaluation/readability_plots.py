"""``readability.png``: the data-size curve of :mod:`gvfrl.evaluation.readability_run`."""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["plot_readability"]


def plot_readability(lines, names, path) -> None:
    """Pearson correlation against training rows, one panel per target, one line per scope
    (pooled rows); the GVF predictor's scores as hollow markers at its training rows."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pooled = [ln for ln in lines if ln["road"] == "all"]
    scopes = list(dict.fromkeys(ln["scope"] for ln in pooled))
    cols = min(len(names), 5)
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.6 * rows), squeeze=False, sharey=True)
    colors = {s: f"C{i}" for i, s in enumerate(scopes)}
    for ax, name in zip(axes.flat, names):
        for scope in scopes:
            sup = sorted((ln["n_train_rows"], ln["corr"]) for ln in pooled
                         if ln["model"] == "supervised" and ln["scope"] == scope
                         and ln["target"] == name and ln["corr"] is not None)
            if sup:
                ax.plot(*zip(*sup), "o-", color=colors[scope], label=scope, ms=3)
            gvf = [(ln["n_train_rows"], ln["corr"]) for ln in pooled
                   if ln["model"] == "gvf" and ln["scope"] == scope and ln["target"] == name
                   and ln["corr"] is not None]
            if gvf:
                ax.plot(*zip(*gvf), "s", mfc="none", color=colors[scope], ms=6, label=f"{scope}: GVF")
        ax.set_xscale("log", base=2)
        ax.set_title(name, fontsize=9)
        ax.set_ylim(-0.1, 1.0)
        ax.axhline(0.0, color="0.8", lw=0.5)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(names):]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("corr with target")
    for ax in axes[-1]:
        ax.set_xlabel("training rows")
    for ax in axes.flat:  # the first panel with something drawn (alpha_t has no GVF square)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
            break
    fig.suptitle("Readability: supervised regression of the GVF targets (squares: the GVF)", fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
