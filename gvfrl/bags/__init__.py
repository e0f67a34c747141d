"""The rosbag pipeline: reading ROS1/ROS2 bags, synchronizing on a 10 Hz grid, labelling with
alpha/beta from centre waypoints, image preprocessing, writing the processed dataset, and
(collector side) writing bags and the expert's waypoints.

See ``docs/bags.md``. Importing this package does not import torch.
"""

from .config import (
    BagTopicsConfig,
    CollectConfig,
    FieldMap,
    GridConfig,
    ImageConfig,
    ProcessConfig,
    RoadSpec,
    StreamConfig,
    register_configs,
)
from .errors import BagError

__all__ = [
    "BagError",
    "BagTopicsConfig",
    "CollectConfig",
    "FieldMap",
    "GridConfig",
    "ImageConfig",
    "ProcessConfig",
    "RoadSpec",
    "StreamConfig",
    "register_configs",
    "build_dataset",
]


def build_dataset(cfg, verbose: bool = True):
    """Bags -> dataset (see :func:`gvfrl.bags.build.build_dataset`)."""
    from .build import build_dataset as _build

    return _build(cfg, verbose=verbose)
