"""Hydra schemas of the offline algorithms: ``algo=gvf``, ``algo=gvf_bcq``, ``algo=e2e_bcq``.

The sections mirror :class:`gvfrl.gvf.trainer.GVFTrainConfig` and
:class:`gvfrl.agents.offline.BCQTrainConfig` field for field (lists where those use
sequences), so a wrong key or type fails at start-up with its name; the trainers' own
``__post_init__`` checks the values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["GVFSection", "BCQSection", "GVFAlgoConfig", "BCQAlgoConfig", "register_configs",
           "gvf_train_config", "bcq_train_config"]


@dataclass
class GVFSection:
    capacity: int = 500_000
    warmup: int = 100_000
    batch_size: int = 128
    lr_gvf: float = 1e-4
    lr_behavior: float = 1e-4
    total_updates: int = 5_000_000
    gammas: list = field(default_factory=lambda: [0.0, 0.5, 0.9, 0.95])
    cumulant_names: list = field(default_factory=lambda: ["alpha", "beta"])
    correction: str = "resampling"
    scale_cumulant: bool = True
    tau_std: list = field(default_factory=lambda: [0.1, 0.1])
    eta_low: list = field(default_factory=lambda: [-math.pi / 2, 0.0])
    eta_high: list = field(default_factory=lambda: [math.pi / 2, 1.0])
    g_min: float = 1e-3
    rho_range: list = field(default_factory=lambda: [0.0, 100.0])
    flip: bool = True
    push_per_update: int = 1
    push_chunk: int = 128
    cycle_data: bool = True
    refresh_every: int = 0
    light: bool = False
    channels_last: bool = True
    fused_adam: bool = True
    fuse_next: bool = False
    precision: str = "fp32"  # fp32 | bf16 (autocast; see GVFTrainConfig)
    image_hw: list = field(default_factory=lambda: [60, 120])
    log_every: int = 100
    checkpoint_every: int = 10_000
    history_size: int = 10_000


@dataclass
class BCQSection:
    total_updates: int = 5_000_000
    batch_size: int = 128
    lr: float = 1e-4
    gamma: float = 0.99
    hidden: int = 256
    latent_dim: int = 4
    kl_weight: float = 0.5
    num_action_samples: int = 10
    lmbda: float = 0.75
    phi: float = 0.05
    tau: float = 0.005
    action_low: list = field(default_factory=lambda: [-math.pi / 2, 0.1])
    action_high: list = field(default_factory=lambda: [math.pi / 2, 0.6])
    flip: bool = True
    light: bool = False
    log_every: int = 100
    checkpoint_every: int = 10_000


@dataclass
class GVFAlgoConfig:
    """``algo=gvf``: the GVF predictions alone (Algorithm 2)."""

    name: str = "gvf"
    gvf: GVFSection = field(default_factory=GVFSection)


@dataclass
class BCQAlgoConfig:
    """``algo=gvf_bcq`` (GVFs, then BCQ on psi) or ``algo=e2e_bcq`` (BCQ on pixels; the
    ``gvf`` section is unused there)."""

    name: str = "gvf_bcq"
    gvf: GVFSection = field(default_factory=GVFSection)
    bcq: BCQSection = field(default_factory=BCQSection)
    policy_samples: int = 10  # candidates at deployment (reference code: 100)


def register_configs(cs) -> None:
    cs.store(group="algo", name="gvf_schema", node=GVFAlgoConfig)
    cs.store(group="algo", name="bcq_schema", node=BCQAlgoConfig)


def _plain(section) -> dict:
    from omegaconf import OmegaConf
    return OmegaConf.to_container(section, resolve=True) if not isinstance(section, dict) else section


def gvf_train_config(section, seed: int):
    """GVFTrainConfig of the ``algo.gvf`` section; a bad value is reported under that path."""
    from ..gvf.trainer import GVFTrainConfig
    try:
        return GVFTrainConfig(**_plain(section), seed=seed)
    except ValueError as err:
        raise ValueError(f"algo.gvf: {err}") from None


def bcq_train_config(section, seed: int):
    """BCQTrainConfig of the ``algo.bcq`` section; a bad value is reported under that path."""
    from .offline import BCQTrainConfig
    try:
        return BCQTrainConfig(**_plain(section), seed=seed)
    except ValueError as err:
        raise ValueError(f"algo.bcq: {err}") from None
