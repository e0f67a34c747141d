"""GVF learning: target policies, proposals, feeders and the trainer."""

from .feeders import OfflineFeeder, OnlineFeeder
from .policies import FixedAction, Gaussian, LastActionGaussian, UniformBox, UniformPolicy
from .learner import GVFLearner, GVFLearnerConfig
from .trainer import GVFTrainConfig, GVFTrainer, NonFiniteLossError

__all__ = [
    "FixedAction",
    "GVFLearner",
    "GVFLearnerConfig",
    "GVFTrainConfig",
    "GVFTrainer",
    "Gaussian",
    "LastActionGaussian",
    "NonFiniteLossError",
    "OfflineFeeder",
    "OnlineFeeder",
    "UniformBox",
    "UniformPolicy",
]
