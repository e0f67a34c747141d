"""TorchRL losses of gvfrl."""

from .bcq import BCQLoss
from .behavior import BehaviorLoss
from .gvf import GVFLoss
from .target_update import FusedSoftUpdate

__all__ = ["BCQLoss", "BehaviorLoss", "FusedSoftUpdate", "GVFLoss"]
