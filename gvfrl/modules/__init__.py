"""Neural networks of gvfrl (feature extractor, GVF head, behavior discriminator, psi)."""

from .networks import (
    LIGHT_CHANNELS,
    PAPER_CHANNELS,
    BehaviorNetwork,
    GVFNetwork,
    ImageStateEncoder,
    PredictiveRepresentation,
    make_behavior_discriminator,
    make_gvf_predictor,
)

__all__ = [
    "LIGHT_CHANNELS",
    "PAPER_CHANNELS",
    "BehaviorNetwork",
    "GVFNetwork",
    "ImageStateEncoder",
    "PredictiveRepresentation",
    "make_behavior_discriminator",
    "make_gvf_predictor",
]
