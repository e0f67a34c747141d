"""The Jackal camera as a config value (env.camera, collect's camera, the pipeline's camera):
its defaults are the simulator's, bad values name the field, and the value reaches the render."""

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from gvfrl.config import CameraSchema, camera_model, make_env_from_config
from gvfrl.sim.camera import JACKAL_CAMERA

ROOT = Path(__file__).resolve().parents[1]


def test_default_section_is_the_simulators_camera():
    assert camera_model(None) is JACKAL_CAMERA
    assert camera_model(OmegaConf.structured(CameraSchema)) == JACKAL_CAMERA


@pytest.mark.parametrize("field,value", [("f", 0.0), ("mount_height", -0.1), ("pitch", 1.6), ("max_range", 0.0)])
def test_bad_camera_values_name_the_field(field, value):
    section = OmegaConf.structured(CameraSchema)
    section[field] = value
    with pytest.raises(ValueError, match=f"camera.{field} = "):
        camera_model(section)


def test_collect_validation_names_the_camera_field():
    from gvfrl.bags.config import CollectConfig, validate_collect
    cfg = CollectConfig()
    cfg.camera.pitch = 0.0
    with pytest.raises(ValueError, match=r"config field camera.pitch"):
        validate_collect(cfg)


def _bright_runs(img_row):
    on = np.concatenate([[False], img_row > 180, [False]])
    return int(np.sum(on[1:] & ~on[:-1]))


@pytest.mark.parametrize("f,both_lines", [(760.0, False), (500.0, True)])
def test_env_camera_reaches_the_render(f, both_lines):
    """Centred on a straight side of the rectangle, row 50 of the policy image sees the ground
    0.52 m ahead: the default lens's half-width there (0.32 m) misses both tape lines (at
    0.38-0.43 m), a wider lens (f = 500 px) sees both."""
    from gvfrl.config import JackalEnvConfig
    cfg = OmegaConf.structured(JackalEnvConfig)
    cfg.camera.f, cfg.scene.enabled, cfg.road = f, False, "rectangle"
    env = make_env_from_config(cfg, actuation_noise=False)
    from gvfrl.envs.camera_sim import ImageEffects
    env.sim.effects = ImageEffects.none()
    env.reset(seed=0)
    assert env.sim.camera.f == f and env.sim.camera.pitch == JACKAL_CAMERA.pitch
    env.sim.reset(env.np_random, 1.0, 0.0, 0.0, 0.0)
    img = env.sim.render_policy()
    assert _bright_runs(img[50]) == (2 if both_lines else 0)
    assert _bright_runs(img[20]) == 2  # farther ahead both cameras see both lines


def test_pipeline_passes_one_camera_to_collect_and_evaluate(tmp_path, monkeypatch):
    """The pipeline's camera reaches the bags, the evaluations and the prediction check; its
    random-walk controller reaches the bags and the check's laps."""
    import gvfrl.bags.collect as collect_mod
    import gvfrl.evaluation as evaluation
    import gvfrl.evaluation.predictions as predictions
    import gvfrl.pipeline as pipeline
    seen = {}
    def fake_collect(c):
        seen["collect"] = c
        Path(c.out).mkdir(parents=True)
    monkeypatch.setattr(collect_mod, "collect", fake_collect)
    monkeypatch.setattr(predictions, "evaluate_predictions", lambda c, out: seen.setdefault("check", c))
    monkeypatch.setattr(evaluation, "evaluate", lambda c, out: seen.setdefault("evaluate", c))
    pipeline._register()
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("pipeline", overrides=[f"out={tmp_path}", "camera.f=500", "camera.pitch=0.5",
                                             "controller.skip_angle=1.0", "methods=[pure_pursuit]"])
        pipeline._collect(cfg, tmp_path)
        pipeline._check_predictions(cfg, tmp_path, tmp_path / "policy.pt", 0)
        with pytest.raises(Exception):  # the stub writes no summary.csv to read back
            pipeline._evaluate(cfg, tmp_path, {})
    for section in (seen["collect"].camera, seen["evaluate"].env.camera, seen["check"].env.camera):
        assert camera_model(section) == camera_model(cfg.camera) != JACKAL_CAMERA
    assert seen["collect"].controller.skip_angle == seen["check"].states.behavior.skip_angle == 1.0
