"""Layout helpers shared by every figure of the plot app (matplotlib, Agg backend).

* :func:`panel_grid`: a constrained-layout figure with n panels;
* :func:`outside_legend`: one legend for the figure, below its panels (never over the data);
* :func:`wrap_title`: a title broken into lines that fit the figure's width;
* :func:`save`: suptitle (wrapped), save, close;
* :func:`layout_problems`: what is cut off at an edge or covers data (used by the tests).

Constrained layout (rather than ``tight_layout``) reserves room for the suptitle, the
figure legend and colorbars, so none of them overlaps a panel.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["panel_grid", "outside_legend", "wrap_title", "save", "layout_problems",
           "CHAR_WIDTH_EM"]

#: the width of an average character of the default font (DejaVu Sans), in em; used to
#: estimate how many characters fit a line (generous: real text is a little narrower).
CHAR_WIDTH_EM = 0.62


def panel_grid(n: int, cols: int = 3, width: float = 4.4, height: float = 3.0):
    """A constrained-layout figure with ``n`` panels of ``width`` x ``height`` inches
    (unused grid cells hidden): ``(fig, [ax, ...])``."""
    cols = max(1, min(cols, n))
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows + 0.6),
                             squeeze=False, layout="constrained")
    flat = list(axes.flat)
    for ax in flat[n:]:
        ax.axis("off")
    return fig, flat[:n]


def outside_legend(fig, axes, title: str | None = None, fontsize: float = 8) -> None:
    """One legend for the whole figure below the panels, with each label once."""
    handles: dict = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                   ncols=min(len(handles), 4), fontsize=fontsize, title=title,
                   title_fontsize=fontsize)


def wrap_title(text: str, width_in: float, fontsize: float, margin: float = 0.9) -> str:
    """``text`` with its lines broken at spaces so that each fits ``margin`` x ``width_in``
    inches at ``fontsize`` points (existing line breaks are kept)."""
    chars = max(10, int(margin * width_in * 72.0 / (CHAR_WIDTH_EM * fontsize)))
    return "\n".join(textwrap.fill(line, chars, break_on_hyphens=False)
                     for line in text.split("\n"))


def save(fig, path, title: str = "", fontsize: float = 11, dpi: int = 100) -> Path:
    """Give ``fig`` its suptitle (wrapped to the figure's width), write it to ``path``
    (folders created) and close it; returns the path."""
    path = Path(path)
    if title:
        fig.suptitle(wrap_title(title, fig.get_figwidth(), fontsize), fontsize=fontsize)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _panels(fig) -> list:
    """The figure's visible data axes (colorbars excluded)."""
    return [ax for ax in fig.axes if ax.axison and ax.get_label() != "<colorbar>"]


def _overlap(a, b, tol: float) -> bool:
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tol) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tol)


def layout_problems(fig, tol: float = 1.0, draw: bool = True) -> list[str]:
    """What a reader would find unreadable in ``fig`` as sentences (``draw``: draw it first,
    which runs its layout; False for a figure just saved):

    * a suptitle, panel title or axis label not wholly inside the figure (cut at an edge);
    * a suptitle or panel title overlapping a panel's data area;
    * a legend overlapping a panel's data area (covering data).

    ``tol`` is the overlap in pixels that is tolerated. An empty list means none found.
    """
    if draw:
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    panels = _panels(fig)
    problems = []

    def inside(what: str, artist) -> None:
        if artist is None or not artist.get_visible() or not getattr(artist, "get_text",
                                                                     lambda: "x")():
            return
        b = artist.get_window_extent(renderer)
        if b.x0 < box.x0 - tol or b.x1 > box.x1 + tol or b.y0 < box.y0 - tol or b.y1 > box.y1 + tol:
            problems.append(f"{what} {getattr(artist, 'get_text', lambda: '')()!r} extends "
                            f"outside the figure ({b.x0:.0f}..{b.x1:.0f} x {b.y0:.0f}..{b.y1:.0f}"
                            f" px, figure {box.x1:.0f} x {box.y1:.0f})")

    def clear_of_panels(what: str, artist, own=None) -> None:
        if artist is None or not artist.get_visible():
            return
        b = artist.get_window_extent(renderer)
        for ax in panels:
            if ax is not own and _overlap(b, ax.bbox, tol):
                problems.append(f"{what} overlaps the panel {ax.get_title()!r}")

    suptitle = fig._suptitle  # matplotlib keeps it here (no public getter)
    inside("suptitle", suptitle)
    clear_of_panels("suptitle", suptitle if suptitle is not None and suptitle.get_text() else None)
    for ax in panels:
        for what, t in (("title", ax.title), ("x label", ax.xaxis.label),
                        ("y label", ax.yaxis.label)):
            inside(what, t)
        if ax.title.get_text():
            clear_of_panels(f"title {ax.get_title()!r}", ax.title, own=ax)
        if ax.get_legend() is not None:
            clear_of_panels(f"legend of {ax.get_title()!r}", ax.get_legend())
    for leg in fig.legends:
        inside("legend", leg)
        clear_of_panels("figure legend", leg)
    return problems
