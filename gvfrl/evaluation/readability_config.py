"""Structured config of ``python -m gvfrl.readability`` (stored as ``readability_schema``).

``conf/readability.yaml`` is validated against it: a misspelt key or a wrong type stops the app
naming the field. The values the issue leaves open are choices, documented in
docs/evaluation.md ("Can the predictions be read?").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from ..config import TorcsEnvConfig
from .torcs_rollouts import DriverConfig

__all__ = ["ReadabilityConfig", "TorcsRolloutsConfig", "register_readability_config",
           "check_readability_config", "WORLDS"]

#: where the rows come from: processed Jackal datasets, or TORCS-like rollouts recorded on the fly
WORLDS = ("jackal", "torcs")


@dataclass
class TorcsRolloutsConfig:
    """``world=torcs``: rollouts of the noisy driver (:mod:`gvfrl.evaluation.torcs_rollouts`).

    Args:
        train_roads: tracks the regressors train on (the end of each episode held out);
            null = every training track of ``envs/torcs``.
        eval_roads: tracks scored on every row; null = ``env.test_roads``.
        frames_per_road, eval_frames_per_road: rows recorded per track (10 Hz frames).
        seed: seed of the training tracks' rollouts (track k: seed + k); the evaluation
            tracks use seed + 1000 + k.
        driver: the noisy driver (:class:`gvfrl.evaluation.torcs_rollouts.DriverConfig`).
        env: the TORCS-like env (image noise, max speed) as in training.
    """

    train_roads: Optional[list] = None
    eval_roads: Optional[list] = None
    frames_per_road: int = 4000
    eval_frames_per_road: int = 2000
    seed: int = 0
    driver: DriverConfig = field(default_factory=DriverConfig)
    env: TorcsEnvConfig = field(default_factory=TorcsEnvConfig)


@dataclass
class ReadabilityConfig:
    """``python -m gvfrl.readability``: supervised regressors of the GVF targets.

    Args:
        world: ``jackal`` (rows of processed datasets) or ``torcs`` (rollouts of a noisy driver
            on the TORCS-like tracks, recorded by the run: the ``torcs`` section;
            ``--config-name readability_torcs``).
        dataset: the processed dataset of the training roads (``python -m gvfrl.process``);
            the last ``holdout_fraction`` of each bag is held out (``world=jackal``).
        eval_datasets: processed datasets of other roads (validation, test): every row scored.
        torcs: the rollouts of ``world=torcs`` (:class:`TorcsRolloutsConfig`).
        cumulants: the dataset fields whose values and returns are the targets (the GVF's
            ``algo.gvf.cumulants``; ``[alpha, beta_ahead]`` for a dataset processed or relabelled
            with ``beta_ahead_m``); ``world=torcs``: alpha and beta only.
        gammas: the continuations of the return targets (the GVF's; the Jackal default).
        scale_cumulant: (1 - gamma) scaling of the returns (the GVF's ``scale_cumulant``).
        truncation_tol: a return is scored if its segment goes on for gamma^K <= tol steps.
        holdout_fraction: share of each training bag held out (its end).
        gap_steps: rows before the held-out part left out of training (10 Hz steps).
        fractions: the data-size curve: first share of each bag's training rows per model;
            empty (``fractions=[]``) with a ``gvf_predictor``: score the GVF only.
        light: the light extractor (as the results' GVF, ``algo.gvf.light``) or paper-sized.
        frame_lags: the frames the regressors see, stacked as channels: lags in 10 Hz rows
            (``[0]``: the current frame, the paper's input; ``[0, 10]`` adds the frame 1 s
            earlier in the same bag, its first frame where the bag is shorter), as the GVF's
            ``algo.gvf.frame_lags``.
        steps, batch_size, lr: Adam updates of each model (the same for every fraction).
        flip: the paper's flip augmentation (half of each batch mirrored).
        gvf_predictor: a ``predictor.pt`` or GVF-BCQ ``policy.pt`` scored on the same rows
            (its predictions against the data's returns at its gammas), or null.
        seed: seed of the batches and the initial weights.
        threads: torch CPU threads (0 = torch's default).
        out_dir: output folder; null = Hydra's run folder.
        plots: write ``readability.png``.
        progress: tqdm bar over each model's updates.
    """

    world: str = "jackal"
    dataset: Optional[str] = None
    eval_datasets: list = field(default_factory=list)
    torcs: TorcsRolloutsConfig = field(default_factory=TorcsRolloutsConfig)
    cumulants: list = field(default_factory=lambda: ["alpha", "beta"])
    gammas: list = field(default_factory=lambda: [0.0, 0.5, 0.9, 0.95])
    scale_cumulant: bool = True
    truncation_tol: float = 1e-3
    holdout_fraction: float = 0.15
    gap_steps: int = 20
    fractions: list = field(default_factory=lambda: [0.125, 0.25, 0.5, 1.0])
    light: bool = True
    frame_lags: list = field(default_factory=lambda: [0])
    steps: int = 3000
    batch_size: int = 64
    lr: float = 3e-4
    flip: bool = True
    gvf_predictor: Optional[str] = None
    seed: int = 0
    threads: int = 0
    out_dir: Optional[str] = None
    plots: bool = True
    progress: bool = True


def check_readability_config(cfg) -> None:
    """Raises ValueError naming the field (``readability.<field> = <value>: <why>``)."""
    def bad(name, why):
        raise ValueError(f"readability.{name} = {getattr(cfg, name)!r}: {why}")

    if cfg.world not in WORLDS:
        bad("world", f"must be one of {WORLDS}")
    if cfg.world == "jackal" and not cfg.dataset:
        bad("dataset", "world=jackal reads a processed dataset: set dataset=<folder> "
            "(python -m gvfrl.process), or world=torcs to record TORCS-like rollouts")
    if cfg.world == "torcs":
        t = cfg.torcs
        for name in ("frames_per_road", "eval_frames_per_road"):
            if int(getattr(t, name)) < 1:
                raise ValueError(f"readability.torcs.{name} = {getattr(t, name)!r}: must be >= 1")
        if int(t.driver.episode_steps) < 2:
            raise ValueError(f"readability.torcs.driver.episode_steps = {t.driver.episode_steps!r}: must be >= 2")
    cums = [str(c) for c in cfg.cumulants]
    if not cums or len(set(cums)) != len(cums):
        bad("cumulants", "need distinct dataset field names, e.g. [alpha, beta]")
    from ..data.flip import NEGATED_KEYS
    if cfg.flip and any(c not in NEGATED_KEYS for c in cums):
        bad("cumulants", f"flip=true negates every target under the mirror: cumulants must be among "
            f"{[k for k in NEGATED_KEYS if k not in ('cumulant', 'lowdim')]} (or flip=false)")
    if cfg.world == "torcs" and cums != ["alpha", "beta"]:
        bad("cumulants", "world=torcs records alpha and beta only: cumulants=[alpha,beta]")
    if not list(cfg.gammas) or any(not 0.0 <= float(g) < 1.0 for g in cfg.gammas):
        bad("gammas", "need at least one gamma, each in [0, 1)")
    if not list(cfg.fractions) and not cfg.gvf_predictor:
        bad("fractions", "need at least one fraction (an empty list only scores a gvf_predictor)")
    if any(not 0.0 < float(f) <= 1.0 for f in cfg.fractions):
        bad("fractions", "each fraction must lie in (0, 1]")
    hist = list(cfg.frame_lags)
    if not hist or any(int(h) != h or int(h) < 0 for h in hist) or len(set(hist)) != len(hist):
        bad("frame_lags", "need distinct whole numbers of rows >= 0, e.g. [0] or [0, 10]")
    if not 0.0 < cfg.holdout_fraction < 1.0:
        bad("holdout_fraction", "must lie in (0, 1)")
    if cfg.gap_steps < 0:
        bad("gap_steps", "must be >= 0")
    if not 0.0 < cfg.truncation_tol < 1.0:
        bad("truncation_tol", "must lie in (0, 1)")
    for name in ("steps", "batch_size"):
        if getattr(cfg, name) < 1:
            bad(name, "must be >= 1")
    if cfg.lr <= 0:
        bad("lr", "must be > 0")


_REGISTERED = False


def register_readability_config():
    """Store ``readability_schema`` in Hydra's ConfigStore (idempotent)."""
    global _REGISTERED
    from hydra.core.config_store import ConfigStore
    cs = ConfigStore.instance()
    if not _REGISTERED:
        cs.store(name="readability_schema", node=ReadabilityConfig)
        _REGISTERED = True
    return cs
