"""TorchRL losses of gvfrl."""

from .bcq import BCQLoss
from .behavior import BehaviorLoss
from .gvf import GVFLoss

__all__ = ["BCQLoss", "BehaviorLoss", "GVFLoss"]
