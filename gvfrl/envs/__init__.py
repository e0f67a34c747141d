"""Gymnasium environments of the camera road worlds; importing this module registers
``gvfrl/JackalLane-v0`` and ``gvfrl/TorcsLike-v0``."""

import gymnasium as gym

from .camera_sim import CameraSim, ImageEffects, Labels
from .jackal import JackalLaneEnv
from .torcs import TorcsLikeEnv, priority_probabilities

__all__ = ["BatchedGymEnv", "CameraSim", "ImageEffects", "Labels", "JackalLaneEnv", "TorcsLikeEnv",
           "priority_probabilities"]

for _id, _entry in (("gvfrl/JackalLane-v0", "gvfrl.envs.jackal:JackalLaneEnv"),
                    ("gvfrl/TorcsLike-v0", "gvfrl.envs.torcs:TorcsLikeEnv")):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry)


def __getattr__(name):
    # BatchedGymEnv imports torchrl: loaded on first use, so the gymnasium envs stay light
    if name == "BatchedGymEnv":
        from .batched import BatchedGymEnv
        return BatchedGymEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
