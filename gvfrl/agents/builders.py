"""``make_*`` factories of the train app (TorchRL sota-implementations' ``utils.py``).

Each builds one learner from the composed Hydra config (``cfg``: the ``train`` config) and the
run folder; :mod:`gvfrl.train` then reads top to bottom: build, resume, train, save.
Values derived from the data are derived here once and travel with the artifacts: the image
size is the dataset's, and the predictor's description (:func:`predictor_spec`) is stored in
``predictor.pt`` and in the policy file, from which evaluation rebuilds everything.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

__all__ = ["runtime_options", "make_gvf_trainer", "predictor_spec", "save_predictor", "make_bcq_trainer"]


def runtime_options(cfg) -> dict:
    """The run options every trainer takes: ``device``, ``compile``, ``cudagraphs``."""
    return {"device": cfg.get("device", "auto"), "compile": bool(cfg.get("compile", False)),
            "cudagraphs": bool(cfg.get("cudagraphs", False))}


def make_gvf_trainer(cfg, dataset, out_dir: Path):
    """The offline GVF trainer of ``algo.gvf`` on ``dataset`` (image size read from it)."""
    from ..gvf.trainer import GVFTrainer
    from .offline_config import gvf_train_config
    gcfg = gvf_train_config(cfg.algo.gvf, cfg.seed)
    gcfg = dataclasses.replace(gcfg, image_hw=tuple(int(v) for v in dataset.get("pixels").shape[-2:]))
    replay = cfg.get("replay") or {}
    trainer = GVFTrainer.offline(gcfg, dataset, out_dir=out_dir, replay_storage=replay.get("storage", "auto"),
                                 replay_max_fraction=replay.get("max_fraction", 0.8), **runtime_options(cfg))
    # the distance of a beta_ahead cumulant travels with the predictor (predictor_spec)
    trainer.beta_ahead_m = dataset_beta_ahead_m(cfg.dataset) if "beta_ahead" in gcfg.cumulants else 0.0
    return trainer


def predictor_spec(trainer) -> dict:
    """What rebuilds a trained predictor: prediction count (the psi width is it + 3), size,
    discounts, cumulants (and a beta_ahead cumulant's distance, m), image size; derived once,
    from the trainer's config."""
    c = trainer.config
    return {"n_phi": len(c.cumulants) * len(c.gammas), "light": bool(c.light), "gammas": list(c.gammas),
            "cumulants": list(c.cumulants), "image_hw": list(c.image_hw),
            "frame_lags": [int(v) for v in c.frame_lags],
            "beta_ahead_m": float(getattr(trainer, "beta_ahead_m", 0.0))}


def save_predictor(path: Path, trainer) -> Path:
    """``predictor.pt``: the predictor's state dict and :func:`predictor_spec`."""
    from ..training import save_atomic
    return save_atomic({"state_dict": trainer.predictor.state_dict(), **predictor_spec(trainer)}, path)


def dataset_beta_ahead_m(path) -> float:
    """The distance (m) of the ``beta_ahead`` label of the processed dataset at ``path`` (its
    meta.json's ``config.beta_ahead_m``): the value the oracle's closed loop must use."""
    from ..data.dataset import labelled_beta_ahead_m
    d = labelled_beta_ahead_m(path)
    if not d > 0:
        raise ValueError(f"dataset {path}: no beta_ahead label (meta.json config.beta_ahead_m = {d}); add it with "
                         f"`python -m gvfrl.process out={path} relabel=true beta_ahead_m=<m>`")
    return d


def make_bcq_trainer(cfg, dataset, out_dir: Path, gvf_trainer=None):
    """BCQ of ``algo.bcq``: on psi of the trained predictor (GVF-BCQ, ``gvf_trainer`` given), on
    the true low-dimensional state (``algo=lowdim_bcq``, the oracle) or on pixels (E2E-BCQ).
    Returns the trainer and the policy file's spec."""
    from .offline import BCQTrainer, ImageTransitions, LowDimTable, PsiTable, make_e2e_extractor
    from .offline_config import bcq_train_config
    bcfg = bcq_train_config(cfg.algo.bcq, cfg.seed)
    if cfg.algo.name != "e2e_bcq" and [int(v) for v in bcfg.frame_lags] != [0]:
        raise ValueError(f"algo.bcq.frame_lags = {list(bcfg.frame_lags)}: only E2E-BCQ's BCQ reads images; "
                         f"{cfg.algo.name}'s BCQ reads a state vector (GVF-BCQ's frames: algo.gvf.frame_lags)")
    if cfg.algo.name == "lowdim_bcq":
        keys = [str(k) for k in cfg.algo.get("lowdim_keys", ["alpha", "beta"])]
        sampler = LowDimTable(dataset, flip=bcfg.flip, generator=torch.Generator().manual_seed(cfg.seed),
                              progress=cfg.progress, lowdim_keys=keys)
        trainer = BCQTrainer(bcfg, sampler, sampler.state_dim, out_dir=out_dir, state_key=sampler.state_key,
                             **runtime_options(cfg))
        spec = {"image_hw": [int(v) for v in dataset.get("pixels").shape[-2:]], "state": sampler.state_key,
                "lowdim_keys": keys, "beta_ahead_m": dataset_beta_ahead_m(cfg.dataset) if "beta_ahead" in keys else 0.0}
    elif gvf_trainer is not None:  # the psi table lives where the predictor was trained
        predictor = gvf_trainer.predictor
        gen = torch.Generator(device=next(predictor.parameters()).device).manual_seed(cfg.seed)
        sampler = PsiTable(dataset, predictor, flip=bcfg.flip, generator=gen, progress=cfg.progress,
                           frame_lags=gvf_trainer.config.frame_lags)
        trainer = BCQTrainer(bcfg, sampler, sampler.state_dim, out_dir=out_dir, **runtime_options(cfg))
        spec = predictor_spec(gvf_trainer)
    else:
        sampler = ImageTransitions(dataset, flip=bcfg.flip, generator=torch.Generator().manual_seed(cfg.seed),
                                   frame_lags=bcfg.frame_lags)
        hw = [int(v) for v in dataset.get("pixels").shape[-2:]]
        ext = make_e2e_extractor(*hw, light=bcfg.light, in_channels=len(bcfg.frame_lags))
        trainer = BCQTrainer(bcfg, sampler, ext.module.out_features, feature_extractor=ext, out_dir=out_dir,
                             **runtime_options(cfg))
        spec = {"image_hw": hw}
    spec["policy_samples"] = int(cfg.algo.policy_samples)
    return trainer, spec
