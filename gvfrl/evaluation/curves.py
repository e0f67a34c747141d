"""Training curves from TorchRL CSVLogger folders and mean +- std over Hydra multirun seeds.

TorchRL's ``CSVLogger(exp_name, log_dir)`` writes each scalar to
``<log_dir>/<exp_name>/scalars/<name>.csv``, one ``step,value`` line per call, no header
(a name with "/" becomes subfolders). :func:`find_scalar_dirs` finds every ``scalars``
folder below a path; :func:`plot_experiment` draws each scalar (raw and smoothed) to
``scalars/<name>.png`` next to its CSV and all of an experiment's scalars in one overview
``<exp>/curves.png`` (the appendix's Fig. 14 when it is a GVF run: TD loss per GVF, behavior
loss, mean rho, buffer size; a red dashed line marks the step the buffer first reaches its
largest size, i.e. when it is full).

A Hydra multirun folder has numbered run subfolders, each with ``.hydra/overrides.yaml``.
:func:`aggregate_multirun` groups the runs by their overrides without the seed
(any override whose key contains "seed") and computes, for every scalar, the mean and the
standard deviation (population, ddof = 0: a choice) over the group's runs at the steps all of
them logged; :func:`plot_multirun` writes ``<multirun>/aggregate/<scalar>.csv``
(group, step, mean, std, n) and a PNG with one mean curve and a +-std band per group.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["read_scalar_csv", "find_scalar_dirs", "load_scalars", "ema_smooth",
           "plot_experiment", "is_multirun", "multirun_runs", "read_overrides", "group_key",
           "aggregate_multirun", "plot_multirun", "buffer_full_step", "safe_name"]


def read_scalar_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of a CSVLogger scalar file (``step,value`` lines; a header is skipped)."""
    path = Path(path)
    steps, values = [], []
    with path.open() as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            parts = line.split(",")
            try:
                if len(parts) != 2:
                    raise ValueError
                s, v = float(parts[0]), float(parts[1])
            except ValueError:
                if n == 1:  # a header line
                    continue
                raise ValueError(f"{path}:{n}: expected 'step,value', got {line!r}") from None
            steps.append(s)
            values.append(v)
    return np.asarray(steps, np.float64), np.asarray(values, np.float64)


def find_scalar_dirs(folder) -> list[Path]:
    """Every CSVLogger ``scalars`` folder under ``folder`` (itself included), sorted."""
    folder = Path(folder)
    found = [p for p in folder.rglob("scalars") if p.is_dir()]
    if folder.name == "scalars" and folder.is_dir():
        found.append(folder)
    return sorted(set(found))


def load_scalars(scalars_dir) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{scalar name (path below ``scalars`` without .csv): (steps, values)}."""
    scalars_dir = Path(scalars_dir)
    out = {}
    for p in sorted(scalars_dir.rglob("*.csv")):
        name = p.relative_to(scalars_dir).with_suffix("").as_posix()
        out[name] = read_scalar_csv(p)
    return out


def ema_smooth(values, weight: float = 0.9) -> np.ndarray:
    """Debiased exponential moving average: m_t = w m_{t-1} + (1 - w) x_t, m_t / (1 - w^t).

    ``weight`` in [0, 1); 0 returns the values unchanged.
    """
    if not 0.0 <= weight < 1.0:
        raise ValueError(f"smoothing weight must be in [0, 1), got {weight}")
    x = np.asarray(values, np.float64)
    out = np.empty_like(x)
    m = 0.0
    for i, v in enumerate(x):
        m = weight * m + (1.0 - weight) * v
        out[i] = m / (1.0 - weight ** (i + 1))
    return out


def safe_name(name: str) -> str:
    """A file-name-safe version of a scalar name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "__", name)


def buffer_full_step(scalars: dict) -> float | None:
    """The first step at which a ``buffer``-size scalar reaches its largest value and then
    stays there (the buffer is full), if any; a buffer still growing at the last log is not."""
    for name, (steps, values) in scalars.items():
        if "buffer" in name.lower() and len(values) > 1 and values.max() > values.min():
            first = int(np.argmax(values >= values.max()))
            if first < len(values) - 1:
                return float(steps[first])
    return None


def _draw(ax, steps, values, smooth: float, name: str, full_at: float | None) -> None:
    ax.plot(steps, values, color="C0", alpha=0.3, lw=0.8, label="raw")
    if len(values) > 1 and smooth > 0:
        ax.plot(steps, ema_smooth(values, smooth), color="C0", lw=1.6,
                label=f"smoothed (EMA {smooth:g})")
    if full_at is not None:
        ax.axvline(full_at, color="red", ls="--", lw=1.0, label="buffer full")
    ax.set_title(name, fontsize=9)
    ax.set_xlabel("step")
    ax.grid(alpha=0.3)


def plot_experiment(scalars_dir, smooth: float = 0.9) -> list[Path]:
    """PNG per scalar next to its CSV, plus ``<exp>/curves.png`` with all of them."""
    scalars_dir = Path(scalars_dir)
    scalars = {k: v for k, v in load_scalars(scalars_dir).items() if len(v[0])}
    if not scalars:
        return []
    full_at = buffer_full_step(scalars)
    written = []
    for name, (steps, values) in scalars.items():
        fig, ax = plt.subplots(figsize=(6, 3.6))
        _draw(ax, steps, values, smooth, name, full_at)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = scalars_dir / f"{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    n = len(scalars)
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.2 * rows), squeeze=False)
    for ax, (name, (steps, values)) in zip(axes.flat, scalars.items()):
        _draw(ax, steps, values, smooth, name, full_at)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(scalars_dir.parent.name)
    fig.tight_layout()
    path = scalars_dir.parent / "curves.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    written.append(path)
    return written


# ----------------------------------------------------------------------------------------------
# Hydra multirun
# ----------------------------------------------------------------------------------------------
def multirun_runs(folder) -> list[Path]:
    """The numbered run subfolders of a Hydra multirun folder (those with overrides.yaml)."""
    folder = Path(folder)
    runs = [p for p in folder.iterdir()
            if p.is_dir() and p.name.isdigit() and (p / ".hydra" / "overrides.yaml").is_file()]
    return sorted(runs, key=lambda p: int(p.name))


def is_multirun(folder) -> bool:
    """True when ``folder`` has numbered subfolders holding ``.hydra/overrides.yaml``."""
    return Path(folder).is_dir() and bool(multirun_runs(folder))


def read_overrides(run_dir) -> list[str]:
    """The override strings of a Hydra run (``.hydra/overrides.yaml``)."""
    import yaml
    path = Path(run_dir) / ".hydra" / "overrides.yaml"
    data = yaml.safe_load(path.read_text()) or []
    if not isinstance(data, list) or not all(isinstance(s, str) for s in data):
        raise ValueError(f"{path}: expected a list of 'key=value' strings, got {data!r}")
    return data


def group_key(overrides: list[str], seed_pattern: str = "seed") -> str:
    """The overrides without those whose key contains ``seed_pattern``, sorted and joined."""
    keep = []
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        if seed_pattern not in key.lower():
            keep.append(o)
    return ",".join(sorted(keep)) or "(default)"


def _run_scalars(run_dir: Path) -> dict:
    out = {}
    for sd in find_scalar_dirs(run_dir):
        out.update(load_scalars(sd))
    return out


def aggregate_multirun(folder) -> dict[str, dict[str, dict]]:
    """{scalar: {group: {"step", "mean", "std", "n"}}} over each group's seeds.

    The statistics use the steps logged by every run of the group (their intersection); the
    std is the population standard deviation (ddof = 0).
    """
    groups: dict[str, list[dict]] = {}
    for run in multirun_runs(folder):
        groups.setdefault(group_key(read_overrides(run)), []).append(_run_scalars(run))
    result: dict[str, dict[str, dict]] = {}
    for g, runs in groups.items():
        names = sorted(set().union(*(r.keys() for r in runs)))
        for name in names:
            series = [r[name] for r in runs if name in r]
            common = series[0][0]
            for steps, _ in series[1:]:
                common = np.intersect1d(common, steps)
            if len(common) == 0:
                continue
            mat = np.stack([np.interp(common, s, v) for s, v in series])
            result.setdefault(name, {})[g] = {"step": common, "mean": mat.mean(0),
                                              "std": mat.std(0), "n": len(series)}
    return result


def plot_multirun(folder, out_dir=None) -> list[Path]:
    """Write ``aggregate/<scalar>.csv`` and ``.png`` (mean +- std per group)."""
    folder = Path(folder)
    out = Path(out_dir) if out_dir is not None else folder / "aggregate"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, groups in aggregate_multirun(folder).items():
        stem = safe_name(name)
        csv_path = out / f"{stem}.csv"
        with csv_path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["group", "step", "mean", "std", "n"])
            for g, st in groups.items():
                for s, m, sd in zip(st["step"], st["mean"], st["std"]):
                    w.writerow([g, f"{s:g}", repr(float(m)), repr(float(sd)), st["n"]])
        fig, ax = plt.subplots(figsize=(6.5, 4))
        for i, (g, st) in enumerate(groups.items()):
            ax.plot(st["step"], st["mean"], color=f"C{i}", lw=1.5, label=f"{g} (n={st['n']})")
            ax.fill_between(st["step"], st["mean"] - st["std"], st["mean"] + st["std"],
                            color=f"C{i}", alpha=0.2)
        ax.set_title(f"{name}: mean ± std over seeds", fontsize=10)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        png = out / f"{stem}.png"
        fig.savefig(png, dpi=100)
        plt.close(fig)
        written += [csv_path, png]
    return written
