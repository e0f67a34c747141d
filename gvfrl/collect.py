"""``python -m gvfrl.collect``: drive the simulated Jackal and write ROS bags (Hydra app).

Config: ``conf/collect.yaml`` with schema :class:`gvfrl.bags.config.CollectConfig`. Writes
bags, ``waypoints/``, ``roads.yaml`` (feed it to ``python -m gvfrl.process roads_file=...``)
and truth files. See ``docs/bags.md``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from gvfrl.bags.config import register_configs

register_configs()


@hydra.main(version_base="1.3", config_path="../conf", config_name="collect")
def main(cfg: DictConfig) -> None:
    """Collect the bags described by ``cfg`` into ``cfg.out``."""
    from gvfrl.bags.collect import collect

    try:
        collect(OmegaConf.to_object(cfg))
    except (FileExistsError, ValueError) as err:
        raise SystemExit(f"gvfrl.collect: error: {err}") from None


if __name__ == "__main__":
    main()
