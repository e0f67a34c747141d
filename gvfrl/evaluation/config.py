"""Structured (dataclass) configs of the closed-loop evaluation app ``python -m gvfrl.evaluate``.

The schemas are stored in Hydra's ConfigStore by :func:`register_eval_configs`, so every YAML
file of ``conf/evaluate.yaml`` and ``conf/policy/*.yaml`` is validated against them: an unknown
key or a value of the wrong type fails at start-up with the field's name.

Values the paper does not state are marked "(choice)" here and in ``docs/evaluation.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from gvfrl.config import JackalEnvConfig, register_configs

__all__ = [
    "LocalizationNoiseConfig",
    "PurePursuitPolicyConfig",
    "MPCPolicyConfig",
    "CheckpointPolicyConfig",
    "GridConfig",
    "EvaluateConfig",
    "register_eval_configs",
    "TEST_ROADS",
]

#: The paper's three test roads and their damaged-marking variants (appendix, Fig. 8).
TEST_ROADS = ["rectangle_round", "oval", "complex",
              "rectangle_round-D", "oval-D", "complex-D"]


@dataclass
class LocalizationNoiseConfig:
    """AMCL-like localization error added to the true pose for localization-based controllers.

    The appendix says LIDAR localization "was repeatable to within roughly 5 centimeters".
    Modelled (choice) as a slowly varying bias, a first-order Gauss-Markov process per axis with
    stationary standard deviation ``bias_std`` and correlation time ``bias_tau_s``, plus white
    jitter of ``jitter_std`` per step. With the defaults the total position error has a
    standard deviation of sqrt(0.04^2 + 0.02^2) ~ 4.5 cm per axis. Lengths m, angles rad, s.
    """

    enabled: bool = True
    bias_std: float = 0.04
    bias_tau_s: float = 5.0
    jitter_std: float = 0.02
    yaw_bias_std: float = 0.03
    yaw_jitter_std: float = 0.01


@dataclass
class PurePursuitPolicyConfig:
    """:class:`gvfrl.sim.controllers.PurePursuit` on the true pose (an oracle reference).

    ``speed`` (m/s): the commanded speed; None drives at the run's maximum speed.
    ``lookahead`` (m): distance along the centre waypoints to the target point (choice).
    ``localization``: pose noise; off by default (the oracle reference).
    """

    name: str = "pure_pursuit"
    label: str = "PP"
    lookahead: float = 0.35
    speed: Optional[float] = None
    localization: LocalizationNoiseConfig = field(
        default_factory=lambda: LocalizationNoiseConfig(enabled=False))


@dataclass
class MPCPolicyConfig:
    """The MPC baseline (``gvfrl.control.mpc``) fed the true pose plus the AMCL-like error.

    ``speed``: reference speed (m/s), None = the run's maximum speed. ``options``: keyword
    arguments passed unchanged to the MPC constructor (horizon, weights, waypoint processing:
    see ``gvfrl.control.mpc``).
    """

    name: str = "mpc"
    label: str = "MPC"
    speed: Optional[float] = None
    options: dict = field(default_factory=dict)
    calibrate_slip: bool = True  # the model knows the floor's yaw slip (a choice)
    localization: LocalizationNoiseConfig = field(default_factory=LocalizationNoiseConfig)


@dataclass
class CheckpointPolicyConfig:
    """A learned TorchRL actor (GVF-BCQ, E2E-BCQ, ...) loaded from ``path``.

    ``loader``: "module:function" called as ``function(path, env, device)`` and returning a
    TensorDictModule that reads ``pixels``/``speed``/``last_action`` (batch of 1) and writes
    ``action``; None = ``torch.load(path, weights_only=False)``: a policy file of
    ``gvfrl.agents.offline.save_policy`` (``python -m gvfrl.train``'s ``policy.pt``) is rebuilt
    with ``gvfrl.agents.offline.load_policy``, any other whole pickled module used as is.
    ``num_samples``: BCQ candidate actions per step (None = the trained value).
    ``device``: torch device of the actor; ``torch_threads``: intra-op threads per worker.
    """

    name: str = "checkpoint"
    label: str = "GVF-BCQ"
    path: str = MISSING
    loader: Optional[str] = None
    num_samples: Optional[int] = None
    device: str = "auto"  # auto | cpu | cuda | cuda:N (auto: CUDA when present)
    action_key: str = "action"
    torch_threads: int = 1


@dataclass
class GridConfig:
    """The evaluation grid: every road x max speed x direction (appendix, Test Results)."""

    roads: list = field(default_factory=lambda: list(TEST_ROADS))
    max_speeds: list = field(default_factory=lambda: [0.4, 0.25])
    directions: list = field(default_factory=lambda: ["ccw", "cw"])


@dataclass
class EvaluateConfig:
    """``python -m gvfrl.evaluate``: closed-loop runs of one policy over the grid.

    Args:
        env: the Jackal simulator (road, direction, max_speed and time_limit are set per run).
        policy: one of the ``policy`` group (pure_pursuit, mpc, checkpoint).
        grid: roads, max speeds (m/s) and directions.
        duration_s: length of each run (s); the paper's runs last exactly 300 s.
        seed: base seed; each run's seed derives from it and the run's name, so a run is
            reproduced exactly whatever the worker count or grid order.
        workers: processes (spawn); 0 or 1 runs serially in this process.
        out_dir: output folder; None = Hydra's run folder.
        method: name used in tables (e.g. "GVF-BCQ"); None = ``policy.label``.
        plots: draw distribution and trajectory PNGs.
        progress: show a tqdm bar.
    """

    env: JackalEnvConfig = field(default_factory=JackalEnvConfig)
    policy: Any = MISSING
    grid: GridConfig = field(default_factory=GridConfig)
    duration_s: float = 300.0
    seed: int = 0
    workers: int = 2
    out_dir: Optional[str] = None
    method: Optional[str] = None
    plots: bool = True
    progress: bool = True


_REGISTERED = False


def register_eval_configs() -> ConfigStore:
    """Store the schemas (``evaluate_schema``, ``policy/<name>_schema``); idempotent."""
    global _REGISTERED
    cs = register_configs()
    if not _REGISTERED:
        cs.store(name="evaluate_schema", node=EvaluateConfig)
        cs.store(group="policy", name="pure_pursuit_schema", node=PurePursuitPolicyConfig)
        cs.store(group="policy", name="mpc_schema", node=MPCPolicyConfig)
        cs.store(group="policy", name="checkpoint_schema", node=CheckpointPolicyConfig)
        _REGISTERED = True
    return cs
