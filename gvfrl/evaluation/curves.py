"""Training curves from TorchRL CSVLogger folders and mean +- std over Hydra multirun seeds.

TorchRL's ``CSVLogger(exp_name, log_dir)`` writes each scalar to
``<log_dir>/<exp_name>/scalars/<name>.csv``, one ``step,value`` line per call, no header
(a name with "/" becomes subfolders). :func:`find_scalar_dirs` finds every ``scalars``
folder below a path; :func:`plot_experiment` draws one experiment (one learner of one run):

* ``<exp>/training.png``: every training scalar in one multi-panel figure (raw and smoothed),
  losses first, then the TD errors of all GVFs in one panel, the behavior discriminator, the
  mean importance ratio rho_bar and the rest (the appendix's Fig. 14 for a GVF run); a red
  dashed line marks the step the replay buffer first reaches its largest size (full);
* ``<exp>/evaluation.png``: the ``eval_<metric>_<track>`` scalars logged during training (the
  TORCS runs), one panel per metric, one line per test track plus their mean;
* with ``per_scalar``, also one PNG per scalar next to its CSV (``scalars/<name>.png``).

A Hydra multirun folder has numbered run subfolders, each with ``.hydra/overrides.yaml``.
:func:`aggregate_multirun` groups the runs by their overrides without the seed
(any override whose key contains "seed") and computes, for every scalar, the mean and the
standard deviation (population, ddof = 0: a choice) over the group's runs at the steps all of
them logged (:func:`mean_std`); :func:`plot_multirun` writes ``<multirun>/aggregate/``
``aggregate.csv`` (scalar, group, step, mean, std, n) and ``sweep.png`` (one panel per
scalar, one mean curve and a +-std band per group); ``per_scalar`` adds one PNG per scalar.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .figures import outside_legend, panel_grid, save  # noqa: E402

__all__ = ["read_scalar_csv", "find_scalar_dirs", "load_scalars", "ema_smooth",
           "plot_experiment", "plot_training", "plot_run_evaluation", "training_panels",
           "evaluation_metrics", "scalar_label", "step_label", "is_multirun", "multirun_runs",
           "read_overrides", "group_key", "mean_std", "aggregate_multirun", "plot_multirun",
           "buffer_full_step", "safe_name",
           "TRAINING_FIGURE", "EVALUATION_FIGURE", "SWEEP_FIGURE", "AGGREGATE_CSV"]

TRAINING_FIGURE = "training.png"
EVALUATION_FIGURE = "evaluation.png"
SWEEP_FIGURE = "sweep.png"
AGGREGATE_CSV = "aggregate.csv"

#: scalar name (without a ``train_`` prefix) -> panel title with its unit.
LABELS = {
    "loss_gvf": "GVF loss (sum of TD losses)",
    "td_error": "mean squared TD error per GVF",
    "loss_behavior": "behavior discriminator loss (BCE)",
    "behavior_accuracy": "behavior discriminator accuracy (fraction)",
    "rho_bar": "mean importance ratio ρ̄",
    "rho_ess": "effective sample size of ρ (fraction of the buffer)",
    "buffer_size": "replay buffer size (transitions)",
    "loss_vae": "BCQ VAE loss",
    "loss_qvalue": "BCQ critic loss (squared TD)",
    "loss_actor": "actor loss (−Q)",
    "pred_value": "BCQ predicted Q-value",
    "q_value": "critic Q-value",
    "target_value": "critic target value",
    "loss_value": "critic loss (squared TD)",
    "loss_actor_ddpg": "actor loss (−Q)",
    # eval_<metric>_<track> (gvfrl.agents.online.EVAL_METRICS)
    "episode_length": "episode length (steps of 0.1 s)",
    "mean_abs_alpha": "mean |α| (lane centeredness, normalized)",
    "mean_abs_beta": "mean |β| (road angle, rad)",
    "speed_jerk_std": "std of Δ target-speed action per step",
    "return": "episode return",
    "mean_speed_kmh": "mean speed (km/h)",
}

#: CSVLogger experiment name -> what its steps count.
STEP_UNITS = {"ddpg": "environment frames", "gvf": "GVF update step", "bcq": "BCQ update step"}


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


# ----------------------------------------------------------------------------------------------
# Names -> panels
# ----------------------------------------------------------------------------------------------
def _base(name: str) -> str:
    return name.rsplit("/", 1)[-1].removeprefix("train_")


def scalar_label(name: str) -> str:
    """A panel title for a scalar: its meaning and unit where known, else the name."""
    base = _base(name)
    if base.startswith("td_error_") and base != "td_error_mean":
        return f"squared TD error, GVF {base.removeprefix('td_error_')}"
    if base == "td_error_mean":
        return "mean squared TD error (all GVFs)"
    label = LABELS.get(base)
    return f"{label}\n{name}" if label else name


def step_label(scalars_dir) -> str:
    """The x-axis label of an experiment's curves (what its steps count)."""
    return STEP_UNITS.get(Path(scalars_dir).parent.name, "step")


def _panel_rank(name: str) -> int:
    base = _base(name)
    if "loss" in base and "behavior" not in base:
        return 0
    if base.startswith("td_error"):
        return 1
    if "behavior" in base:
        return 2
    if "rho" in base:
        return 3
    return 4


def training_panels(names) -> list[tuple[str, list[str]]]:
    """(title, scalars) of the training figure's panels, in reading order.

    Every training scalar (not ``eval_*``) has its own panel except the per-GVF TD errors
    (``[train_]td_error_<gvf>`` and their mean), which share one. Order: by the folder part
    of the name (``gvf/``, ``bcq/`` in a sweep), then losses, TD errors, behavior
    discriminator, rho_bar, the rest (alphabetical within each).
    """
    train = sorted(n for n in names if not _base(n).startswith("eval_"))
    td = [n for n in train if _base(n).startswith("td_error")]
    panels = [(scalar_label(n), [n]) for n in train if n not in td]
    if td:
        title = LABELS["td_error"] if len(td) > 1 else scalar_label(td[0])
        panels.append((title, td))
    return sorted(panels, key=lambda p: (p[1][0].rpartition("/")[0], _panel_rank(p[1][0]),
                                         p[1][0]))


def evaluation_metrics(names) -> dict[str, dict[str, str]]:
    """{metric: {track: scalar}} of the ``eval_<metric>_<track>`` scalars.

    The metrics are those logged with a ``mean`` track (``eval_<metric>_mean``, the mean over
    the test tracks); the track is what follows the metric. Other ``eval_*`` scalars become a
    metric of their own with the single track "".
    """
    evals = sorted(n for n in names if n.startswith("eval_"))
    metrics = sorted({n[5:-5] for n in evals if n.endswith("_mean")}, key=len, reverse=True)
    out: dict[str, dict[str, str]] = {}
    for n in evals:
        for m in metrics:
            if n.startswith(f"eval_{m}_"):
                out.setdefault(m, {})[n[len(m) + 6:]] = n
                break
        else:
            out.setdefault(n[5:], {})[""] = n
    known = list(LABELS)
    return dict(sorted(out.items(), key=lambda kv: (known.index(kv[0]) if kv[0] in known
                                                    else len(known), kv[0])))


def _style(ax, title: str, xlabel: str) -> None:
    ax.set_title(title, fontsize=9, wrap=True)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


# ----------------------------------------------------------------------------------------------
# One experiment
# ----------------------------------------------------------------------------------------------
def _draw_series(ax, steps, values, smooth: float, color, label: str | None) -> None:
    if len(values) > 1 and smooth > 0:
        ax.plot(steps, values, color=color, alpha=0.25, lw=0.8)
        ax.plot(steps, ema_smooth(values, smooth), color=color, lw=1.5, label=label)
    else:
        ax.plot(steps, values, color=color, lw=1.5, marker="." if len(values) < 30 else None,
                label=label)


def _td_label(name: str) -> str:
    base = _base(name).removeprefix("td_error_")
    return "mean of GVFs" if base == "mean" else f"GVF {base}"


def plot_training(scalars_dir, smooth: float = 0.9, title: str | None = None) -> Path | None:
    """``<exp>/training.png``: :func:`training_panels` of the experiment; None if it has none.

    Each curve is drawn faint (raw) and solid (debiased EMA ``smooth``); the per-GVF panel
    has one colour per GVF (log scale when all positive) and the figure's legend below.
    """
    scalars_dir = Path(scalars_dir)
    scalars = {k: v for k, v in load_scalars(scalars_dir).items() if len(v[0])}
    panels = training_panels(scalars)
    if not panels:
        return None
    full_at = buffer_full_step(scalars)
    xlabel = step_label(scalars_dir)
    fig, axes = panel_grid(len(panels))
    for ax, (ptitle, names) in zip(axes, panels):
        for i, name in enumerate(names):
            label = _td_label(name) if len(names) > 1 else None
            color = "k" if label == "mean of GVFs" else f"C{i % 10}"
            _draw_series(ax, *scalars[name], smooth, color, label)
        if full_at is not None:
            ax.axvline(full_at, color="red", ls="--", lw=1.0)
        _style(ax, ptitle, xlabel)
        if len(names) > 1 and all(scalars[n][1].min() > 0 for n in names):
            ax.set_yscale("log")  # the GVFs' errors differ by orders of magnitude
    outside_legend(fig, axes, title="GVF (TD-error panel)")
    note = (f"faint: raw, solid: EMA {smooth:g}" if smooth > 0 else "raw")
    if full_at is not None:
        note += f"; red dashed: buffer full at step {full_at:g}"
    title = title or f"Training curves: {scalars_dir.parent}"
    return save(fig, scalars_dir.parent / TRAINING_FIGURE, f"{title}\n({note})")


def plot_run_evaluation(scalars_dir, title: str | None = None) -> Path | None:
    """``<exp>/evaluation.png``: :func:`evaluation_metrics`, one panel per metric, one line
    per test track and their mean (black, dashed, drawn below them); None when nothing was
    evaluated."""
    scalars_dir = Path(scalars_dir)
    scalars = {k: v for k, v in load_scalars(scalars_dir).items() if len(v[0])}
    metrics = evaluation_metrics(scalars)
    if not metrics:
        return None
    xlabel = step_label(scalars_dir)
    fig, axes = panel_grid(len(metrics))
    tracks = sorted({t for per in metrics.values() for t in per if t != "mean"})
    for ax, (metric, per_track) in zip(axes, metrics.items()):
        for i, track in enumerate(tracks):
            if track in per_track:
                ax.plot(*scalars[per_track[track]], color=f"C{i % 10}", lw=1.0, marker=".",
                        label=track or metric)
        if "mean" in per_track:
            ax.plot(*scalars[per_track["mean"]], color="k", lw=1.5, ls="--", zorder=1,
                    label="mean of the tracks")
        _style(ax, LABELS.get(metric, metric), xlabel)
    outside_legend(fig, axes, title="test track")
    title = title or f"Evaluation on the test tracks during training: {scalars_dir.parent}"
    return save(fig, scalars_dir.parent / EVALUATION_FIGURE, title)


def _per_scalar_pngs(scalars_dir: Path, scalars: dict, smooth: float) -> list[Path]:
    full_at = buffer_full_step(scalars)
    written = []
    for name, (steps, values) in scalars.items():
        fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
        _draw_series(ax, steps, values, smooth, "C0", None)
        if full_at is not None:
            ax.axvline(full_at, color="red", ls="--", lw=1.0)
        _style(ax, scalar_label(name), step_label(scalars_dir))
        written.append(save(fig, scalars_dir / f"{name}.png", ""))
    return written


def plot_experiment(scalars_dir, smooth: float = 0.9, per_scalar: bool = False,
                    label: str | None = None) -> list[Path]:
    """The training and evaluation figures of one experiment (see the module docstring),
    titled with ``label`` (default: the experiment's folder); ``per_scalar`` adds
    ``scalars/<name>.png`` per scalar. Returns the written paths."""
    scalars_dir = Path(scalars_dir)
    label = label or str(scalars_dir.parent)
    written = [p for p in (plot_training(scalars_dir, smooth, f"Training curves: {label}"),
                           plot_run_evaluation(scalars_dir, "Evaluation on the test tracks "
                                                            f"during training: {label}"))
               if p is not None]
    if per_scalar:
        scalars = {k: v for k, v in load_scalars(scalars_dir).items() if len(v[0])}
        written += _per_scalar_pngs(scalars_dir, scalars, smooth)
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
    """A run's scalars; named ``<exp>/<scalar>`` when it has several experiments (GVF-BCQ:
    ``gvf`` and ``bcq``), whose steps count different things."""
    dirs = find_scalar_dirs(run_dir)
    out = {}
    for sd in dirs:
        prefix = f"{sd.parent.name}/" if len(dirs) > 1 else ""
        out.update({prefix + k: v for k, v in load_scalars(sd).items()})
    return out


def _sweep_step_label(folder: Path, name: str) -> str:
    exp = name.split("/", 1)[0] if "/" in name else None
    if exp in STEP_UNITS:
        return STEP_UNITS[exp]
    for run in multirun_runs(folder):
        dirs = find_scalar_dirs(run)
        if len(dirs) == 1:
            return step_label(dirs[0])
    return "step"


def mean_std(series) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """(steps, mean, std, n) over ``series`` = [(steps, values), ...] at the steps all of them
    logged (population std, ddof = 0); None when there is no series or no common step."""
    series = [(np.asarray(s, np.float64), np.asarray(v, np.float64)) for s, v in series
              if len(s)]
    if not series:
        return None
    common = series[0][0]
    for steps, _ in series[1:]:
        common = np.intersect1d(common, steps)
    if common.size == 0:
        return None
    mat = np.stack([v[np.searchsorted(s, common)] for s, v in series])
    return common, mat.mean(0), mat.std(0), len(series)


def aggregate_multirun(folder) -> dict[str, dict[str, dict]]:
    """{scalar: {group: {"step", "mean", "std", "n"}}} over each group's seeds
    (:func:`mean_std`)."""
    groups: dict[str, list[dict]] = {}
    for run in multirun_runs(folder):
        groups.setdefault(group_key(read_overrides(run)), []).append(_run_scalars(run))
    result: dict[str, dict[str, dict]] = {}
    for g, runs in groups.items():
        for name in sorted(set().union(*(r.keys() for r in runs))):
            agg = mean_std([r[name] for r in runs if name in r])
            if agg is not None:
                result.setdefault(name, {})[g] = dict(zip(("step", "mean", "std", "n"), agg))
    return result


def _draw_groups(ax, groups: dict, colors: dict) -> None:
    for g, st in groups.items():
        c = colors[g]
        ax.plot(st["step"], st["mean"], color=c, lw=1.5, label=f"{g} (n={st['n']})",
                marker="." if len(st["step"]) < 30 else None)
        ax.fill_between(st["step"], st["mean"] - st["std"], st["mean"] + st["std"],
                        color=c, alpha=0.2, lw=0)


def plot_multirun(folder, out_dir=None, per_scalar: bool = False) -> list[Path]:
    """Write ``aggregate/aggregate.csv`` and ``aggregate/sweep.png`` (mean +- std per group,
    one panel per scalar); ``per_scalar`` adds ``aggregate/<scalar>.png``."""
    folder = Path(folder)
    out = Path(out_dir) if out_dir is not None else folder / "aggregate"
    out.mkdir(parents=True, exist_ok=True)
    agg = aggregate_multirun(folder)
    if not agg:
        return []
    csv_path = out / AGGREGATE_CSV
    with csv_path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scalar", "group", "step", "mean", "std", "n"])
        for name, groups in agg.items():
            for g, st in groups.items():
                for s, m, sd in zip(st["step"], st["mean"], st["std"]):
                    w.writerow([name, g, f"{s:g}", repr(float(m)), repr(float(sd)), st["n"]])
    all_groups = sorted({g for groups in agg.values() for g in groups})
    colors = {g: f"C{i % 10}" for i, g in enumerate(all_groups)}
    names = [n for _, ns in training_panels(agg) for n in ns]
    names += [n for n in agg if n not in names]
    fig, axes = panel_grid(len(names))
    for ax, name in zip(axes, names):
        _draw_groups(ax, agg[name], colors)
        _style(ax, scalar_label(name), _sweep_step_label(folder, name))
    outside_legend(fig, axes, title="mean ± std over seeds, per group of overrides")
    written = [csv_path, save(fig, out / SWEEP_FIGURE, f"Sweep {folder}: mean ± std over seeds")]
    if per_scalar:
        for name in names:
            fig, ax = plt.subplots(figsize=(6.5, 4), layout="constrained")
            _draw_groups(ax, agg[name], colors)
            _style(ax, scalar_label(name), _sweep_step_label(folder, name))
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
            written.append(save(fig, out / f"{safe_name(name)}.png",
                                   f"{name}: mean ± std over seeds"))
    return written
