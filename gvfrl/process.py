"""``python -m gvfrl.process``: ROS1/ROS2 bags -> the processed dataset (Hydra app).

Config: ``conf/process.yaml`` with schema :class:`gvfrl.bags.config.ProcessConfig`; the
topic mapping group ``bags`` (``conf/bags/jackal.yaml``). See ``docs/bags.md``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from gvfrl.bags.config import register_configs
from gvfrl.bags.errors import BagError

register_configs()


@hydra.main(version_base="1.3", config_path="../conf", config_name="process")
def main(cfg: DictConfig) -> None:
    """Process the bags of ``cfg.inputs`` into the dataset ``cfg.out`` (with ``relabel=true``: add
    the extra labels to the existing dataset ``cfg.out``)."""
    from gvfrl.bags.build import build_dataset
    from gvfrl.bags.relabel import relabel_dataset
    from gvfrl.data.dataset import DatasetError

    obj = OmegaConf.to_object(cfg)
    try:
        (relabel_dataset if obj.relabel else build_dataset)(obj)
    except (BagError, DatasetError, FileExistsError, FileNotFoundError, ValueError) as err:
        raise SystemExit(f"gvfrl.process: error: {err}") from None


if __name__ == "__main__":
    main()
