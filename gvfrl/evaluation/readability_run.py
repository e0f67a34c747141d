"""One readability run (``python -m gvfrl.readability``): the data-size curve, scored per road.

Writes to the output folder:

* ``readability.csv``: one line per model (``supervised`` or ``gvf``), data fraction, scope,
  road (``all`` = the scope's rows pooled) and target: n, corr, rank_corr, mae, true_std;
* ``readability.json``: the config, row counts and the pooled scores of every model;
* ``readability.png``: correlation against training rows, one panel per target, one line per
  scope (the GVF's scores as single points at the full data).

Scopes: ``train-heldout`` (the held-out end of each training bag) and, for the rows of the
``eval_datasets``, the road's split in ``envs/jackal`` (``validation``, ``test``, ``test-D``
for damaged markings, ``train`` for fresh laps of a training road, ``other`` for a road
without a world file, e.g. a user's own bags). With ``world=torcs`` the rows are rollouts of
the noisy driver recorded by the run (:mod:`gvfrl.evaluation.torcs_rollouts`): episodes of
the training tracks (the end of each held out) and of the evaluation tracks (split from
``envs/torcs``).
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import torch

from .readability import (ReadabilityData, fit_regressor, predict_targets, prefix_rows, score,
                          split_rows, target_names)
from .readability_config import check_readability_config

__all__ = ["road_scope", "run_readability", "CSV_COLUMNS"]

CSV_COLUMNS = ["model", "fraction", "n_train_rows", "scope", "road", "target", "n", "corr",
               "rank_corr", "mae", "true_std", "slope", "tail_mae", "tail_shrink"]


def road_scope(road: str, world: str = "jackal") -> str:
    """The split of a road of ``envs/<world>`` (``test-D`` if its markings are damaged), or
    ``other`` when no world file defines it."""
    from ..sim.worlds import ENVS_DIR, WorldFileError, load_road_spec
    path = Path(ENVS_DIR) / world / f"{road}.yaml"
    if not path.is_file():
        return "other"
    try:
        spec = load_road_spec(path)
    except WorldFileError:
        return "other"
    return f"{spec.split}-D" if spec.base else spec.split


def _load(path: str, cfg) -> ReadabilityData:
    from ..data.dataset import open_dataset
    td, meta = open_dataset(path)
    try:
        return ReadabilityData.from_dataset(td, meta, [float(g) for g in cfg.gammas],
                                            cumulants=[str(c) for c in cfg.cumulants],
                                            scale=cfg.scale_cumulant, tol=cfg.truncation_tol)
    except ValueError as err:
        raise ValueError(f"dataset {path}: {err}") from None


def _sources(cfg, gammas) -> tuple[ReadabilityData, list]:
    """The training rows and ``[(name, rows)]`` of the scored sets: processed datasets
    (``world=jackal``) or TORCS-like rollouts recorded now (``world=torcs``)."""
    if cfg.world == "torcs":
        from ..sim.worlds import list_roads
        from .torcs_rollouts import record_rollouts
        t = cfg.torcs
        kw = dict(driver=t.driver, scale=cfg.scale_cumulant, tol=cfg.truncation_tol, progress=cfg.progress)
        train_roads = list(t.train_roads) if t.train_roads else list_roads("torcs", "train")
        eval_roads = list(t.eval_roads) if t.eval_roads else list(t.env.test_roads)
        train = record_rollouts(t.env, train_roads, int(t.frames_per_road), gammas, seed=int(t.seed), **kw)
        evals = [("torcs rollouts: " + ",".join(eval_roads),
                  record_rollouts(t.env, eval_roads, int(t.eval_frames_per_road), gammas, seed=int(t.seed) + 1000, **kw))]
        return train, evals
    return _load(cfg.dataset, cfg), [(str(p), _load(str(p), cfg)) for p in cfg.eval_datasets]


def _score_rows(pred: np.ndarray, data: ReadabilityData, rows: np.ndarray, scope_of, names, cols):
    """Score lines (scope, road, target, metrics) of predictions ``pred`` (len(rows), len(cols))
    against ``data``'s targets ``cols``: per road and pooled per scope."""
    out = []
    roads = data.road[rows]
    scopes = np.array([scope_of(r) for r in roads], dtype=object)
    groups = [(s, "all", scopes == s) for s in dict.fromkeys(scopes)]
    groups += [(scope_of(r), r, roads == r) for r in dict.fromkeys(roads)]
    true, valid = data.targets[rows].numpy(), data.valid[rows].numpy()
    for scope, road, sel in groups:
        for k, (name, j) in enumerate(zip(names, cols)):
            m = sel & valid[:, j]
            out.append({"scope": scope, "road": road, "target": name,
                        **score(pred[m, k], true[m, j])})
    return out


def run_readability(cfg, out_dir) -> dict:
    """Train the data-size curve's regressors, score them (and ``gvf_predictor``); write the
    outputs. Returns the JSON summary."""
    from tqdm.auto import tqdm

    check_readability_config(cfg)
    if cfg.threads > 0:
        torch.set_num_threads(int(cfg.threads))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    gammas = [float(g) for g in cfg.gammas]
    names = target_names(gammas, [str(c) for c in cfg.cumulants])
    train, evals = _sources(cfg, gammas)
    train_rows, held_rows = split_rows(train.bag_id, cfg.holdout_fraction, cfg.gap_steps)
    scopes: dict = {}

    def scope_of(road, heldout=False):
        if heldout:
            return "train-heldout"
        if road not in scopes:
            scopes[road] = road_scope(road, cfg.world)
        return scopes[road]

    scored = [(train, held_rows, lambda r: scope_of(r, True))]  # (data, rows scored, scope of a road)
    scored += [(d, np.arange(len(d)), scope_of) for _, d in evals]
    lines = []
    all_cols = list(range(len(names)))
    fractions = sorted(float(f) for f in cfg.fractions)
    for f in tqdm(fractions, desc="readability: data sizes", disable=not cfg.progress):
        rows = prefix_rows(train_rows, train.bag_id, f)
        net, mean, std = fit_regressor(train, rows, steps=cfg.steps, batch_size=cfg.batch_size,
                                       lr=cfg.lr, light=cfg.light, flip=cfg.flip, seed=cfg.seed,
                                       progress=cfg.progress, desc=f"fraction {f:g}",
                                       frame_lags=[int(h) for h in cfg.frame_lags])
        for data, score_rows, sc in scored:
            pred = predict_targets(net, mean, std, data, score_rows)
            for line in _score_rows(pred, data, score_rows, sc, names, all_cols):
                lines.append({"model": "supervised", "fraction": f, "n_train_rows": len(rows), **line})
    gvf_info = None
    if cfg.gvf_predictor:
        lines_gvf, gvf_info = _score_gvf(cfg, scored, names)
        lines += [{"model": "gvf", "fraction": 1.0, "n_train_rows": len(train_rows), **ln} for ln in lines_gvf]
    _write_csv(out / "readability.csv", lines)
    summary = {
        "world": str(cfg.world),
        "dataset": str(cfg.dataset) if cfg.world == "jackal" else "torcs rollouts: " + ",".join(dict.fromkeys(train.road)),
        "eval_datasets": [p for p, _ in evals],
        "rows": {"train": int(len(train_rows)), "train_heldout": int(len(held_rows)),
                 **{p: len(d) for p, d in evals}},
        "targets": names, "gvf_predictor": gvf_info,
        "seconds": round(time.perf_counter() - t0, 1),
        "config": _plain(cfg),
        "pooled": [ln for ln in lines if ln["road"] == "all"],
    }
    (out / "readability.json").write_text(json.dumps(summary, indent=1))
    if cfg.plots:
        from .readability_plots import plot_readability
        plot_readability(lines, names, out / "readability.png")
    return summary


def _score_gvf(cfg, scored, names):
    """The GVF predictor's phi against the data's returns of the same names (alpha@g, beta@g)."""
    from .predictions import load_predictor, predict
    pred = load_predictor(cfg.gvf_predictor)
    if [str(c) for c in cfg.cumulants] != list(pred.cumulants):
        raise ValueError(f"readability.gvf_predictor = {cfg.gvf_predictor!r} predicts the cumulants "
                         f"{list(pred.cumulants)}: score it with cumulants=[{','.join(pred.cumulants)}] "
                         f"(readability.cumulants = {list(cfg.cumulants)})")
    if "beta_ahead" in pred.cumulants and cfg.world == "jackal" and pred.beta_ahead_m is not None:
        from ..agents.builders import dataset_beta_ahead_m
        d = dataset_beta_ahead_m(cfg.dataset)
        if abs(d - pred.beta_ahead_m) > 1e-9:
            raise ValueError(f"readability.gvf_predictor = {cfg.gvf_predictor!r} predicts beta_ahead at "
                             f"{pred.beta_ahead_m} m, the dataset {cfg.dataset} holds it at {d} m")
    phi_names = pred.names()
    common = [(k, names.index(n)) for k, n in enumerate(phi_names) if n in names]
    if not common:
        raise ValueError(f"readability.gvf_predictor = {cfg.gvf_predictor!r}: its predictions "
                         f"{phi_names} share no gamma with readability.gammas {list(cfg.gammas)}")
    lines = []
    for data, rows, sc in scored:
        obs = {"pixels": data.frames(rows, pred.frame_lags).numpy(), "speed": data.speed[rows].numpy(),
               "last_action": data.last_action[rows].numpy()}
        phi = predict(pred, obs)[:, [k for k, _ in common]]
        lines += _score_rows(phi, data, rows, sc, [names[j] for _, j in common], [j for _, j in common])
    return lines, {"path": str(cfg.gvf_predictor), "gammas": pred.gammas}


def _plain(cfg) -> dict:
    from omegaconf import OmegaConf
    return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(vars(cfg))


def _write_csv(path: Path, lines) -> None:
    with open(path, "w", newline="") as fd:
        w = csv.DictWriter(fd, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for ln in lines:
            w.writerow({k: ("" if ln.get(k) is None else (round(ln[k], 5) if isinstance(ln[k], float) else ln[k]))
                        for k in CSV_COLUMNS})
