"""Structured (dataclass) configs of the closed-loop evaluation app ``python -m gvfrl.evaluate``.

The schemas are stored in Hydra's ConfigStore by :func:`register_eval_configs`, so every YAML
file of ``conf/evaluate.yaml`` and ``conf/policy/*.yaml`` is validated against them: an unknown
key or a value of the wrong type fails at start-up with the field's name.

Values the paper does not state are marked "(choice)" here and in ``docs/evaluation.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional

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
    """LIDAR scan-matching (AMCL-like) localization as a localization-based controller
    receives it (``gvfrl.sim.localization``; defaults: the real robot of the appendix).

    The appendix: "the localization messages were output at less than 10Hz"; LIDAR
    localization "was repeatable to within roughly 5 centimeters"; the MPC suffered "noisy
    localization with LIDAR scan matching". Modelled (choices) as scans every
    ``update_interval_s`` = [min, max] s (uniform; null = every control step), each estimate
    = the true pose + a repeatable map error (a smooth field of std ``map_error_std`` m /
    ``map_error_yaw_std`` rad, correlation length ``map_error_length_m`` m, fixed by the road)
    + a per-scan error (a first-order Gauss-Markov bias of stationary std ``bias_std``,
    correlation time ``bias_tau_s``, plus white ``jitter_std``: the part that is not
    repeatable, sqrt(0.025^2 + 0.015^2) ~ 2.9 cm per axis, i.e. about 5 cm at 2 std),
    delivered ``latency_s`` = [min, max] s after the scan (uniform). Lengths m, angles rad, s.
    The idealised sensor: ``update_interval_s: null``, ``latency_s: [0, 0]``, map errors 0.
    """

    enabled: bool = True
    bias_std: float = 0.025
    bias_tau_s: float = 5.0
    jitter_std: float = 0.015
    yaw_bias_std: float = 0.02
    yaw_jitter_std: float = 0.01
    map_error_std: float = 0.03
    map_error_yaw_std: float = 0.02
    map_error_length_m: float = 0.6
    update_interval_s: Optional[list] = field(default_factory=lambda: [0.12, 0.3])
    latency_s: list = field(default_factory=lambda: [0.1, 0.3])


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
    """The MPC baseline (``gvfrl.control.mpc``) fed the scan-matching localization.

    ``speed``: reference speed (m/s), None = the run's maximum speed. ``options``: keyword
    arguments passed unchanged to the MPC constructor (horizon, weights, waypoint processing:
    see ``gvfrl.control.mpc``). ``calibrate_slip``: False (the appendix's MPC: the nominal
    unicycle model, "inaccurate modeling of the steering characteristics on carpet floors");
    True = the model identified on the carpet at the reference speed (the idealised MPC,
    ``conf/policy/mpc_ideal.yaml``).
    """

    name: str = "mpc"
    label: str = "MPC"
    speed: Optional[float] = None
    options: dict = field(default_factory=dict)
    calibrate_slip: bool = False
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
    ``localization``: for a policy that reads ``lowdim`` (the oracle, ``algo=lowdim_bcq``): off
    (default) = the simulator's alpha and beta; on = those of the localized pose (the MPC's
    sensor, its defaults the appendix-like ones). ``lowdim_predictor``: for the same policy, a
    ``predictor.pt`` or GVF-BCQ ``policy.pt`` whose alpha@0 and beta@0, read from the camera,
    stand in for the simulator's (the oracle driven by predictions); None = off.
    ``lowdim_predicted``: with ``lowdim_predictor``, the labels taken from it (e.g. ``[alpha]``;
    the others stay the simulator's); None = all of them.
    """

    name: str = "checkpoint"
    label: str = "GVF-BCQ"
    path: str = MISSING
    loader: Optional[str] = None
    num_samples: Optional[int] = None
    device: str = "auto"  # auto | cpu | cuda | cuda:N (auto: CUDA when present)
    action_key: str = "action"
    torch_threads: int = 1
    localization: LocalizationNoiseConfig = field(
        default_factory=lambda: LocalizationNoiseConfig(enabled=False))
    lowdim_predictor: Optional[str] = None
    lowdim_predicted: Optional[List[str]] = None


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
