"""The visual conditions of issue 13 against their definitions: seeded, mirrored by the flip,
the same on both render paths (docs/simulator.md, "Conditions")."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from gvfrl.envs import ImageEffects, JackalLaneEnv
from gvfrl.sim.frame_fields import SHADOW_BINS, centred_box
from gvfrl.sim.camera import JACKAL_CROP, preprocess
from gvfrl.preview import glare_pose
from gvfrl.sim.scene import SceneConfig, _illumination, _layout, dress_world, specular_point
from gvfrl.sim.worlds import load_world

OFF = SceneConfig.none()


def _only(**kw) -> SceneConfig:
    return dataclasses.replace(OFF, **kw)


def _world_xy(world, rows, cols):
    return np.stack([world.x0 + (cols + 0.5) * world.res, world.y1 - (rows + 0.5) * world.res], 1)


def test_room_is_seeded_by_the_road_and_shared_by_its_damaged_variant():
    base, dmg, other = (load_world("jackal", n) for n in ("oval", "oval-D", "kidney"))
    a, b = _layout(base, SceneConfig()), _layout(base, SceneConfig())
    assert a["lamps"] == b["lamps"] and a["window_azimuth"] == b["window_azimuth"]
    np.testing.assert_array_equal(a["strip_edges"], b["strip_edges"])
    assert _layout(dmg, SceneConfig())["lamps"] == a["lamps"]  # same room, other tape
    assert _layout(other, SceneConfig())["lamps"] != a["lamps"]
    assert dress_world(base).scene == dress_world(dmg).scene


def test_lamp_pools_and_ambient_multiply_the_texture():
    world = load_world("jackal", "circle")
    cfg = _only(ambient=0.7, lamps=2, pool_gain=0.5, pool_radius=0.8)
    lay = _layout(world, cfg)
    light = _illumination(world, cfg, lay)
    rows = np.array([100, 700, 1200, 400])
    cols = np.array([150, 900, 300, 1400])
    xy = _world_xy(world, rows, cols)
    want = 0.7 + sum(0.5 * np.exp(-((xy - l) ** 2).sum(1) / (2 * 0.8 ** 2)) for l in lay["lamps"])
    np.testing.assert_allclose(light[rows, cols], want, atol=0.01)  # coarse grid, upsampled
    dressed = dress_world(world, cfg)
    ratio = dressed.texture[rows, cols].astype(float) / world.texture[rows, cols]
    np.testing.assert_allclose(ratio, np.repeat(light[rows, cols, None], 3, 1), atol=0.03)


def test_seams_darken_the_carpet_at_strip_edges_but_not_the_tape():
    world = load_world("jackal", "circle")
    cfg = _only(seam_depth=0.4, seam_width=0.006)
    d = dress_world(world, cfg)
    lay = _layout(world, cfg)
    ratio = d.gray.astype(float) / np.maximum(world.gray, 1)
    carpet = world.gray < 140
    # the carpet factor, recomputed from the strip coordinate u of each texel
    h, w = world.gray.shape
    rr, cc = np.mgrid[0:h:7, 0:w:7]
    xy = _world_xy(world, rr.ravel(), cc.ravel())
    centre = _world_xy(world, np.array([(h - 1) / 2]), np.array([(w - 1) / 2]))[0]
    a = lay["strip_angle"]
    u = (xy - centre) @ np.array([math.cos(a), math.sin(a)])
    dist = np.abs(u[:, None] - lay["strip_edges"][None]).min(1)
    want = 1 - 0.4 * np.exp(-(dist / 0.006) ** 2)
    got = ratio[rr.ravel(), cc.ravel()]
    sel = carpet[rr.ravel(), cc.ravel()] & (world.gray[rr.ravel(), cc.ravel()] > 40)
    assert np.abs(got[sel] - want[sel]).max() < 0.06  # uint8 rounding of dark texels
    assert (want[sel] < 0.7).sum() > 50  # the samples do cross seams
    tape = world.gray > 225
    assert np.abs(d.gray[tape].astype(int) - world.gray[tape]).max() <= 1


def test_clutter_lies_outside_the_lane_and_its_tape():
    world = load_world("jackal", "kidney")
    d = dress_world(world, _only(furniture=4, boxes=6, cables=5))
    changed = np.argwhere(np.abs(d.gray.astype(int) - world.gray) > 3)
    assert len(changed) > 2000  # something was drawn
    dist, _ = world.road._tree.query(_world_xy(world, changed[:, 0], changed[:, 1]))
    edge = world.road.half_width + world.spec.marking.line_width
    assert dist.min() >= edge - 2 * world.res


def test_furniture_shadow_falls_away_from_the_window():
    world = load_world("jackal", "serpent")
    cfg = _only(ambient=0.6, window=0.4, furniture=3)
    lay = _layout(world, cfg)
    light = _illumination(world, cfg, lay)
    az = lay["window_azimuth"]
    d = -cfg.furniture_height / math.tan(cfg.window_elevation) * np.array(
        [math.cos(az), math.sin(az)])
    for poly in lay["tables"]:
        for p, dark in ((poly.mean(0) + d, True), (poly.mean(0), False)):
            col = int((p[0] - world.x0) / world.res)
            row = int((world.y1 - p[1]) / world.res)
            if 0 <= row < light.shape[0] and 0 <= col < light.shape[1]:
                assert (light[row, col] < 0.7) == dark, (p, light[row, col])


def test_specular_point_obeys_the_mirror_law():
    c, lamp = np.array([0.0, 0.0]), np.array([3.0, 1.0])
    s = specular_point(c, 0.32, lamp, 2.6)
    # equal angles: height / ground distance is the same on both sides of the reflection
    assert 0.32 / np.hypot(*(s - c)) == pytest.approx(2.6 / np.hypot(*(lamp - s)))
    u, v = s - c, lamp - c
    assert u[0] * v[1] - u[1] * v[0] == pytest.approx(0.0, abs=1e-12)  # on the line


def _sim(effects, road="rectangle_round", **kw):
    env = JackalLaneEnv(road=road, effects=effects, actuation_noise=False, **kw)
    env.reset(seed=0)
    return env, env.sim


def test_field_grid_projection_inverts_the_pixel_grid():
    env, sim = _sim(ImageEffects.none())
    for to_policy in (True, False):
        fg = sim._field_grid(to_policy)
        h, w = fg.xy.shape[:2]
        for r, c in ((h - 1, 3), (h // 2, w // 2), (int(h * 0.8), w - 5)):
            X, Y = (float(v) for v in fg.xy[r, c])
            assert X < 1e6
            np.testing.assert_allclose(fg.project(X, Y), (c, r), atol=0.02)


def test_robot_shadow_mask_is_the_swept_footprint():
    env, sim = _sim(ImageEffects.none())
    fg = sim._field_grid(True)
    elev, depth = 0.5, 0.3
    length = 0.3 / math.tan(elev)  # the body height over tan(elevation)
    assert fg.shadow_mask(0.0, elev, depth) is None  # window ahead: the shadow falls behind
    m = fg.shadow_mask(math.pi, elev, depth).astype(float) / 255  # window behind
    X, Y = fg.xy[..., 0], fg.xy[..., 1]
    inside = (X < 0.254 + length - 0.1) & (np.abs(Y) < 0.215 - 0.1)
    outside = (X > 0.254 + length + 0.12) | (np.abs(Y) > 0.215 + 0.12)
    assert inside.sum() > 20 and outside.sum() > 1000
    np.testing.assert_allclose(m[inside], 1 - depth, atol=0.01)
    np.testing.assert_allclose(m[outside], 1.0, atol=0.01)
    # bins are symmetric: the mirrored direction stores the mirrored mask
    for k in (3, 29, 32):
        a = fg.shadow_mask(2 * math.pi * k / SHADOW_BINS, elev, depth)
        b = fg.shadow_mask(-2 * math.pi * k / SHADOW_BINS, elev, depth)
        if a is not None:
            assert np.abs(a.astype(int) - b[:, ::-1]).max() <= 1


def _set_pose(sim, x, y, yaw, omega=0.0, v=0.0):
    veh = sim.vehicle
    veh.x, veh.y, veh.yaw, veh.omega, veh.v = x, y, yaw, omega, v


def test_glare_adds_its_defined_highlight_on_the_tape():
    fx = ImageEffects.none()
    one_lamp = dataclasses.replace(SceneConfig(), lamps=1)
    env, sim = _sim(dataclasses.replace(fx, glare=0.9, glare_radius=0.05), scene=one_lamp)
    _, plain = _sim(fx, scene=one_lamp)
    x, y, yaw = glare_pose(sim)
    for s in (sim, plain):
        _set_pose(s, x, y, yaw)
    img, ref = sim.render_policy().astype(float), plain.render_policy().astype(float)
    assert (img - ref).max() > 40  # a visible highlight
    # its definition: ref + 2 g w max(ref - 150, 0), w the Gaussian spot at the mirror point
    fg = sim._field_grid(True)
    cam = sim.camera
    lens = (x + cam.mount_x * math.cos(yaw), y + cam.mount_x * math.sin(yaw))
    S = specular_point(lens, cam.mount_height, sim.world.scene.lamps[0],
                       sim.world.scene.lamp_height)
    d = S - (x, y)
    c, s = math.cos(yaw), math.sin(yaw)
    X, Y = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    w, (r0, r1, c0, c1) = fg.spots([(X, Y)], 0.05)
    c, r = fg.project(X, Y)
    assert r0 <= r < r1 and c0 <= c < c1 and w.max() > 0.8
    want = ref.copy()
    want[r0:r1, c0:c1] += 1.8 * w * np.maximum(ref[r0:r1, c0:c1] - 150, 0)
    assert np.abs(img - np.minimum(want, 255)).max() <= 1
    # the carpet (below 150) never shines
    assert np.all(img[ref < 150] == ref[ref < 150])


def test_motion_blur_is_a_box_over_the_motion():
    fx = dataclasses.replace(ImageEffects.none(), motion_blur_s=0.03)
    env, sim = _sim(fx)
    _, plain = _sim(ImageEffects.none())
    x, y, yaw = sim.pose
    for s in (sim, plain):
        _set_pose(s, x, y, yaw, omega=1.0, v=0.0)
    kx = round(1.0 * 0.03 * sim.camera.f / 8)
    assert sim.blur_kernel() == (kx, 1) and kx == 3
    want = cv2.blur(plain.render_policy(), (3, 1), borderType=cv2.BORDER_REPLICATE)
    assert np.abs(sim.render_policy().astype(int) - want).max() <= 1
    _set_pose(sim, x, y, yaw, omega=-1.0, v=0.0)
    assert sim.blur_kernel() == (3, 1)  # symmetric in the turn direction
    np.testing.assert_allclose(centred_box(4), [0.125, 0.25, 0.25, 0.25, 0.125])


def test_exposure_jumps_arrive_at_their_rate_and_decay():
    fx = dataclasses.replace(ImageEffects.none(), exposure_jump_hz=0.5, exposure_jump_std=0.1,
                             exposure_tau_s=2.0)
    env, sim = _sim(fx)
    n, jumps, prev = 20000, 0, sim.exposure
    decay = math.exp(-0.1 / 2.0)
    for _ in range(n):
        sim.step([0.0, 0.0])
        if abs(sim.exposure - prev * decay) > 1e-12:
            jumps += 1
        prev = sim.exposure
    expected = n * (1 - math.exp(-0.5 * 0.1))
    assert abs(jumps - expected) < 4 * math.sqrt(expected)


def _mirror_pair(effects, road="kidney"):
    # bilinear lookup: nearest can break a float32 tie at a texel boundary on one side only
    kw = dict(road=road, effects=effects, actuation_noise=False, policy_sampling="linear")
    env = JackalLaneEnv(start_offset=0.1, start_heading=0.15, **kw)
    mir = JackalLaneEnv(mirror=True, start_offset=-0.1, start_heading=-0.15, **kw)
    return env, mir


def test_every_condition_is_mirrored_by_the_flip():
    """The mirrored world with its mirrored pose renders the mirrored image, with the room,
    the robot's shadow, the glare, the blur and the exposure on (sensor noise and shake, whose
    draws are not mirrored, off)."""
    env, mir = _mirror_pair(ImageEffects.jackal(noise_std=0.0, shake=0.0))
    o, i = env.reset(seed=0)
    om, im = mir.reset(seed=0)
    seen = {"shadow": 0, "blur": 0}
    diffs = []
    for k in range(120):
        d = np.abs(om["pixels"][0].astype(int) - o["pixels"][0, :, ::-1])
        diffs.append(d.mean())
        assert d.max() <= 2, k
        assert mir.sim.shadow_bin() == (-env.sim.shadow_bin()) % SHADOW_BINS
        seen["blur"] += env.sim.blur_kernel() != (1, 1)
        seen["shadow"] += env.sim._field_grid(True).stored_shadow_mask(
            env.sim.shadow_bin(), env.sim.world.scene.window_elevation, 0.2) is not None
        a = np.array([0.5 * math.sin(k / 6), 0.5])
        o, _, _, _, i = env.step(a)
        om, _, _, _, im = mir.step(a * [-1, 1])
    assert np.mean(diffs) < 0.05
    assert seen["blur"] > 10 and seen["shadow"] > 10  # the effects were on during the drive


def test_glare_is_mirrored():
    fx = dataclasses.replace(ImageEffects.none(), glare=0.9)
    env, mir = _mirror_pair(fx, road="rectangle_round")
    env.reset(seed=0), mir.reset(seed=0)
    x, y, yaw = glare_pose(env.sim)
    _set_pose(env.sim, x, y, yaw)
    _set_pose(mir.sim, x, -y, -yaw)
    a, b = env.sim.render_policy(), mir.sim.render_policy()
    assert np.abs(a.astype(int) - b[:, ::-1]).max() <= 2


@pytest.mark.parametrize("state", ["glare", "turn", "shadow"])
def test_render_paths_agree_with_every_condition(state):
    """policy image == preprocess(sensor frame) within the existing tolerance, in states
    where glare, blur (a fast turn) and the robot's shadow are on."""
    env, sim = _sim(ImageEffects.jackal(noise_std=0.0))
    if state == "glare":
        _set_pose(sim, *glare_pose(sim))
    elif state == "turn":
        _set_pose(sim, *sim.pose, omega=2.0, v=0.4)
        assert sim.blur_kernel()[0] >= 5
    else:
        x, y, _ = sim.pose
        yaw = sim.world.scene.window_azimuth + math.pi  # the window behind the robot
        _set_pose(sim, x, y, yaw)
    frame = sim.render_sensor()
    direct = sim.render_policy()
    mad = np.abs(preprocess(frame, JACKAL_CROP).astype(float) - direct).mean()
    assert mad <= 3.0, (state, mad)
    plain = JackalLaneEnv(road="rectangle_round", effects=ImageEffects.none(),
                          actuation_noise=False)
    plain.reset(seed=0)
    _set_pose(plain.sim, *sim.pose, omega=sim.vehicle.omega, v=sim.vehicle.v)
    effect = direct.astype(float) - plain.sim.render_policy()
    assert np.abs(effect).max() > 15, state  # the condition is visibly there


def test_switches_turn_each_condition_off():
    plain = JackalLaneEnv(road="oval", scene=None, effects=ImageEffects.none())
    room = JackalLaneEnv(road="oval", effects=ImageEffects.none())
    assert plain.sim.world.scene is None and room.sim.world.scene is not None
    o1, _ = plain.reset(seed=0)
    o2, _ = room.reset(seed=0)
    assert np.abs(o1["pixels"].astype(int) - o2["pixels"]).mean() > 3
    none_room = JackalLaneEnv(road="oval", scene=SceneConfig.none(), effects=ImageEffects.none())
    o3, _ = none_room.reset(seed=0)
    assert np.abs(o1["pixels"].astype(int) - o3["pixels"]).max() <= 1
    with pytest.raises(ValueError, match="scene.lamps"):
        JackalLaneEnv(road="oval", scene=dataclasses.replace(SceneConfig(), lamps=-1))
    with pytest.raises(ValueError, match="effects.glare"):
        JackalLaneEnv(road="oval", effects=ImageEffects(glare=-0.1))


def test_config_defaults_are_the_single_copies():
    from omegaconf import OmegaConf

    from gvfrl.config import EffectsConfig, JackalEnvConfig, make_env_from_config
    assert ImageEffects(**dataclasses.asdict(EffectsConfig())) == ImageEffects.jackal()
    cfg = OmegaConf.structured(JackalEnvConfig(road="oval"))
    env = make_env_from_config(cfg)
    assert env.sim.effects == ImageEffects.jackal()
    assert env.sim.world.scene == dress_world(load_world("jackal", "oval")).scene
    cfg.scene.enabled = False
    assert make_env_from_config(cfg).sim.world.scene is None
