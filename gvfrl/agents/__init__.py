"""Agents of gvfrl: networks and deployable policies."""
from .bcq_networks import (
    ActionBox,
    BCQNetworks,
    BCQPerturbation,
    BCQTensorDictModules,
    BCQTwinCritic,
    BCQVAE,
    JACKAL_ACTION_BOX,
    JACKAL_ACTION_HIGH,
    JACKAL_ACTION_LOW,
    TwinCriticColumns,
    make_bcq_networks,
)
from .bcq_policy import BCQPolicy

__all__ = [
    "ActionBox",
    "BCQNetworks",
    "BCQPerturbation",
    "BCQPolicy",
    "BCQTensorDictModules",
    "BCQTwinCritic",
    "BCQVAE",
    "JACKAL_ACTION_BOX",
    "JACKAL_ACTION_HIGH",
    "JACKAL_ACTION_LOW",
    "TwinCriticColumns",
    "make_bcq_networks",
]
