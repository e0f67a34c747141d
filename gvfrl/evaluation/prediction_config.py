"""Structured (dataclass) config of ``python -m gvfrl.evaluate_predictions``.

Stored in Hydra's ConfigStore as ``evaluate_predictions_schema`` by
:func:`register_prediction_configs`; ``conf/evaluate_predictions.yaml`` is validated against
it (a misspelt key or a wrong type stops the app naming the field). Values the paper does not
state are choices, documented in docs/evaluation.md ("Are the predictions right?").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from omegaconf import MISSING

from gvfrl.config import JackalEnvConfig, register_configs

from ..bags.config import ControllerConfig
from .config import TEST_ROADS

__all__ = ["TRAIN_ROADS", "BehaviorConfig", "PredictionStatesConfig",
           "EvaluatePredictionsConfig", "register_prediction_configs"]

#: The Jackal's training roads (``split: train`` in envs/jackal).
TRAIN_ROADS = ["circle", "figure8", "kidney", "rectangle", "serpent", "triangle"]


#: The controller that drives the laps along which states are sampled: the appendix's
#: random-walk controller (:class:`gvfrl.sim.controllers.RandomWalkController`) with the bag
#: collector's settings, so the states resemble the training data's: the collector's own
#: config class (one copy of the defaults). Lengths m, speeds m/s.
BehaviorConfig = ControllerConfig


@dataclass
class PredictionStatesConfig:
    """Where the states come from: one lap per road x direction, driven by ``behavior``.

    ``duration_s``: s driven per lap; ``warmup_s``: s driven before the first sample (the
    start from rest); ``every_s``: s between two sampled states.
    """

    roads: list = field(default_factory=lambda: [*TRAIN_ROADS, *TEST_ROADS])
    directions: list = field(default_factory=lambda: ["ccw", "cw"])
    duration_s: float = 60.0
    warmup_s: float = 2.0
    every_s: float = 1.0
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)


@dataclass
class EvaluatePredictionsConfig:
    """``python -m gvfrl.evaluate_predictions``: learned GVFs against their Monte Carlo truth.

    Args:
        env: the Jackal simulator (road and direction are set per lap; ``max_speed`` is the
            target-speed clip of the laps and of tau's rollouts: the collector's 0.6 m/s).
        predictor: a ``predictor.pt`` (``python -m gvfrl.train algo=gvf``) or a GVF-BCQ
            ``policy.pt``; gammas and network size are read from it.
        states: roads, directions and sampling of the laps.
        n_rollouts: tau rollouts per state.
        tau_std: tau's standard deviations (rad, m/s); must be the trained
            ``algo.gvf.tau_std``.
        tau_dims: the action dimensions tau sets; must be the trained ``algo.gvf.tau_dims``.
            The rollouts keep the other dimensions' last action exactly (the stand-in for
            "as the behavior sets them", :meth:`gvfrl.gvf.policies.LastActionGaussian.truth_std`).
        scale_cumulant: (1 - gamma) cumulant scaling; must be the trained
            ``algo.gvf.scale_cumulant``.
        truncation_tol: sum K steps with gamma^K <= tol for the largest gamma.
        horizon: steps summed; None = from ``truncation_tol``.
        terminate_off_lane: stop the sum when the vehicle leaves the lane (False: as the
            offline learner, which never sees a termination).
        seed: base seed (laps and rollouts derive theirs from it and the lap's name).
        out_dir: output folder; None = Hydra's run folder.
        plots: write the PNGs.
        plot_laps: laps drawn along the lap (``<road>_<direction>``); None = the first lap
            of each road group (train, test, test-D). ``scatter.png`` has every state.
        progress: show a tqdm bar over the laps.
        device: torch device of the predictor: auto | cpu | cuda | cuda:N.
        max_batch: rollouts simulated at once.
    """

    env: JackalEnvConfig = field(default_factory=JackalEnvConfig)
    predictor: str = MISSING
    states: PredictionStatesConfig = field(default_factory=PredictionStatesConfig)
    n_rollouts: int = 100
    tau_std: list = field(default_factory=lambda: [0.1, 0.1])
    tau_dims: list = field(default_factory=lambda: [0, 1])
    scale_cumulant: bool = True
    truncation_tol: float = 1e-3
    horizon: Optional[int] = None
    terminate_off_lane: bool = False
    seed: int = 0
    out_dir: Optional[str] = None
    plots: bool = True
    plot_laps: Optional[list] = None
    progress: bool = True
    device: str = "cpu"
    max_batch: int = 20_000


_REGISTERED = False


def register_prediction_configs():
    """Store ``evaluate_predictions_schema`` (and the env schemas); idempotent."""
    global _REGISTERED
    cs = register_configs()
    if not _REGISTERED:
        cs.store(name="evaluate_predictions_schema", node=EvaluatePredictionsConfig)
        _REGISTERED = True
    return cs
