"""Learning curves over training seeds of the pipeline's learners: mean +- std per step.

With ``pipeline.train_seeds`` the runs live in ``<out>/train/seed<k>/{gvf,bcq}`` (GVF-BCQ) and
``<out>/train_e2e/seed<k>/bcq`` (E2E-BCQ), ``<out>/train_lowdim/seed<k>/bcq`` (the oracle), each a TorchRL CSVLogger folder. Two figures:

* ``gvf_curves.png`` (the appendix's Fig. 14 over seeds): GVF loss, behavior loss, mean
  importance ratio rho_bar, discriminator accuracy and the TD error of every GVF;
* ``bcq_curves.png``: the BCQ losses and value of GVF-BCQ (on psi) and E2E-BCQ (on pixels),
  one line per method, each the mean with a +-std band (population std) over seeds.
"""

from __future__ import annotations

from pathlib import Path

from .curves import find_scalar_dirs, load_scalars, mean_std
from .figures import outside_legend, panel_grid, save

__all__ = ["seed_scalars", "plot_seed_curves"]

GVF_FIRST = ("loss_gvf", "loss_behavior", "rho_bar", "rho_ess", "behavior_accuracy")


def seed_scalars(folder: Path, learner: str) -> list[dict]:
    """The scalars of ``<folder>/seed*/<learner>`` (one dict per seed that has them)."""
    out = []
    for sdir in sorted(Path(folder).glob("seed*")):
        dirs = find_scalar_dirs(sdir / learner) if (sdir / learner).is_dir() else []
        if dirs:
            out.append(load_scalars(dirs[0]))
    return out


def log_scale(name: str, lowest: float | None) -> bool:
    """A loss or TD-error panel is drawn on a log axis when all it plots is positive (``lowest``
    is its smallest plotted value); a negative loss, e.g. the actor's -Q, keeps a linear axis."""
    return name.startswith(("loss_", "td_error")) and lowest is not None and lowest > 0


def _panel(ax, groups: dict, name: str) -> None:
    lowest = None
    for i, (label, runs) in enumerate(groups.items()):
        agg = mean_std([r[name] for r in runs if name in r])
        if agg is None:
            continue
        steps, mean, std, n = agg
        ax.plot(steps, mean, color=f"C{i}", lw=1.3, label=f"{label} (n={n} seeds)")
        ax.fill_between(steps, mean - std, mean + std, color=f"C{i}", alpha=0.2, lw=0)
        low = float((mean - std).min())
        lowest = low if lowest is None else min(lowest, low)
    ax.set_title(name.replace("_", " "), fontsize=9)
    ax.set_xlabel("update", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    if log_scale(name, lowest):
        ax.set_yscale("log")


def _figure(groups: dict, names: list[str], path: Path, title: str) -> Path | None:
    if not names:
        return None
    fig, axes = panel_grid(len(names), cols=4, width=3.6, height=2.6)
    for ax, name in zip(axes, names):
        _panel(ax, groups, name)
    outside_legend(fig, axes, title="mean ± std over training seeds")
    return save(fig, path, title, dpi=90)


def plot_seed_curves(out: Path, out_dir: Path) -> list[Path]:
    """Both figures for a pipeline folder ``out``; returns the written paths."""
    out, written = Path(out), []
    gvf = seed_scalars(out / "train", "gvf")
    if gvf:
        names = sorted({k for r in gvf for k in r})
        names = [n for n in GVF_FIRST if n in names] + [n for n in names if n.startswith("td_error")]
        p = _figure({"GVF": gvf}, names, Path(out_dir) / "gvf_curves.png",
                    "GVF learning over training seeds (the appendix's Fig. 14)")
        written += [p] if p else []
    bcq = {label: runs for label, runs in (("GVF-BCQ", seed_scalars(out / "train", "bcq")),
                                           ("E2E-BCQ", seed_scalars(out / "train_e2e", "bcq")),
                                           ("LowDim-BCQ", seed_scalars(out / "train_lowdim", "bcq"))) if runs}
    if bcq:
        names = sorted({k for runs in bcq.values() for r in runs for k in r})
        p = _figure(bcq, names, Path(out_dir) / "bcq_curves.png", "BCQ learning over training seeds")
        written += [p] if p else []
    return written

