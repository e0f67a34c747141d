"""Replay buffers, importance ratios and read-time augmentation of gvfrl."""

from .flip import flip_, flip_tensors_
from .importance import ImportanceRatio, buffer_rho_bar, rho_ess
from .replay import DATASET_FIELDS, OfflineReplay, TransitionReplay, check_dataset
from .device_replay import DeviceOfflineReplay, make_offline_replay
from .transitions import DatasetTransitions

__all__ = [
    "DATASET_FIELDS",
    "DatasetTransitions",
    "DeviceOfflineReplay",
    "ImportanceRatio",
    "OfflineReplay",
    "TransitionReplay",
    "buffer_rho_bar",
    "check_dataset",
    "flip_",
    "flip_tensors_",
    "make_offline_replay",
    "rho_ess",
]
