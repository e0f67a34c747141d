"""The Hydra configs of gvfrl.process / gvfrl.collect: composed from conf/, typed, validated."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from hydra.errors import ConfigCompositionException

from gvfrl.bags.config import (
    CollectConfig,
    ProcessConfig,
    register_configs,
    validate_collect,
    validate_process,
)

CONF = str(Path(__file__).resolve().parents[1] / "conf")
register_configs()


def _compose(name, overrides=()):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


def test_process_config_composes_to_the_dataclass():
    cfg = OmegaConf.to_object(_compose("process", ["workers=2", "bags.pose.topic=/loc"]))
    assert isinstance(cfg, ProcessConfig)
    assert cfg.workers == 2 and cfg.bags.pose.topic == "/loc"
    assert cfg.bags.action.msgtype == "ackermann_msgs/msg/AckermannDriveStamped"
    assert cfg.bags.pose.fields["yaw"].path == "pose.pose.orientation"
    assert cfg.image.out_hw == (60, 120)
    validate_process(cfg)
    tw = OmegaConf.to_object(_compose("process", ["bags=jackal_twist"]))
    assert tw.bags.action.msgtype == "geometry_msgs/msg/Twist" and tw.bags.action.stamp == "bag"
    assert tw.bags.action.fields["steer"].path == "angular.z"
    assert tw.bags.camera.topic == cfg.bags.camera.topic  # inherited from jackal.yaml


def test_wrong_values_fail_naming_the_field():
    with pytest.raises(ConfigCompositionException, match="grid.rate_hz"):
        _compose("process", ["grid.rate_hz=fast"])
    with pytest.raises(ConfigCompositionException, match="no_such_key"):
        _compose("process", ["grid.no_such_key=1"])
    cfg = OmegaConf.to_object(_compose("process", ["image.factor=7"]))
    with pytest.raises(ValueError, match=r"config field image.factor=7: must divide"):
        validate_process(cfg)
    cfg = OmegaConf.to_object(_compose("process", ["bags.pose.stamp=receive"]))
    with pytest.raises(ValueError, match=r"bags.pose.stamp='receive'"):
        validate_process(cfg)


def test_collect_config():
    cfg = OmegaConf.to_object(_compose("collect", ["format=ros2_mcap", "seconds_per_bag=5"]))
    assert isinstance(cfg, CollectConfig) and cfg.format == "ros2_mcap" and cfg.jpeg_quality == 90
    validate_collect(cfg)
    for override, field in (("format=ros3", "format"), ("camera_rate_hz=3", "camera_rate_hz"),
                            ("localization.rate_hz=12", "localization.rate_hz"), ("directions=[up]", "directions")):
        bad = OmegaConf.to_object(_compose("collect", [override]))
        with pytest.raises(ValueError, match=f"config field {field}"):
            validate_collect(bad)
    with pytest.raises(ConfigCompositionException, match="jpeg_quality"):
        _compose("collect", ["jpeg_quality=high"])


def test_parallel_collection_writes_the_same_bags(tmp_path):
    """workers=2 collects the bags in worker processes: byte for byte the files of workers=1."""
    import hashlib

    from gvfrl.bags.collect import collect
    outs = {}
    for workers in (1, 2):
        cfg = OmegaConf.to_object(_compose("collect", [f"out={tmp_path / str(workers)}", "roads=[circle]",
                                                       "seconds_per_bag=1.0", "test_carpet_fraction=0.5",
                                                       f"workers={workers}", "progress=false"]))
        collect(cfg, verbose=False)
        outs[workers] = {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                         for p in sorted((tmp_path / str(workers)).glob("*.bag"))}
    assert len(outs[1]) == 4 and outs[1] == outs[2]
