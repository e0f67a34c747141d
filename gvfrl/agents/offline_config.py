"""Hydra schemas of the offline algorithms: ``algo=gvf``, ``algo=gvf_bcq``, ``algo=e2e_bcq``.

The sections are built from :class:`gvfrl.gvf.trainer.GVFTrainConfig` and
:class:`gvfrl.agents.offline.BCQTrainConfig` (:func:`section_schema`: the same fields and
defaults, lists where those use sequences, without ``seed``, which is the run's, and without
``image_hw``, which the train app reads from the dataset), so a wrong
key or type fails at start-up with its name; the trainers' own ``__post_init__`` checks the
values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..gvf.trainer import GVFTrainConfig
from ..schema import section_schema
from .offline import BCQTrainConfig

__all__ = ["GVFSection", "BCQSection", "GVFAlgoConfig", "BCQAlgoConfig", "register_configs",
           "gvf_train_config", "bcq_train_config"]


#: keys of earlier versions of ``algo.gvf`` and their names now.
GVF_RENAMED = {"cumulant_names": "cumulants"}

GVFSection = section_schema("GVFSection", GVFTrainConfig, exclude=("seed", "image_hw"), renamed=GVF_RENAMED,
                            module=__name__)
BCQSection = section_schema("BCQSection", BCQTrainConfig, renamed=BCQTrainConfig.RENAMED, module=__name__)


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
    # the oracle's (algo=lowdim_bcq) two label fields of its state [l0, l1, last action, speed]:
    # the appendix's [alpha, beta], or [alpha, beta_ahead] on a dataset with that label
    lowdim_keys: list = field(default_factory=lambda: ["alpha", "beta"])


def register_configs(cs) -> None:
    cs.store(group="algo", name="gvf_schema", node=GVFAlgoConfig)
    cs.store(group="algo", name="bcq_schema", node=BCQAlgoConfig)


def _plain(section) -> dict:
    from omegaconf import OmegaConf
    return OmegaConf.to_container(section, resolve=True) if not isinstance(section, dict) else section


def _refuse_renamed(fields: dict, renamed: dict, where: str) -> dict:
    """Drops the unset placeholders of renamed keys; a set one is an error naming the new key."""
    for old, new in renamed.items():
        if fields.pop(old, None) is not None:
            raise ValueError(f"{where}.{old} was renamed: use {where}.{new}")
    return fields


def gvf_train_config(section, seed: int):
    """GVFTrainConfig of the ``algo.gvf`` section; a bad value is reported under that path."""
    fields = _refuse_renamed(_plain(section), GVF_RENAMED, "algo.gvf")
    try:
        return GVFTrainConfig(**fields, seed=seed)
    except ValueError as err:
        raise ValueError(f"algo.gvf: {err}") from None


def bcq_train_config(section, seed: int):
    """BCQTrainConfig of the ``algo.bcq`` section; a bad value is reported under that path."""
    fields = _refuse_renamed(_plain(section), BCQTrainConfig.RENAMED, "algo.bcq")
    try:
        return BCQTrainConfig(**fields, seed=seed)
    except ValueError as err:
        raise ValueError(f"algo.bcq: {err}") from None
