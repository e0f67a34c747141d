"""The render fast paths against their slow definitions: exact answers, no timing."""

import math

import cv2
import numpy as np
import pytest

from gvfrl.envs import JackalLaneEnv, TorcsLikeEnv
from gvfrl.envs.camera_sim import _NOISE_BIAS, ImageEffects, shake_margin
from gvfrl.sim.camera import (JACKAL_CAMERA, JACKAL_CROP, TORCS_CAMERA, TORCS_CROP, PixelGrid,
                              Renderer)
from gvfrl.sim.road import window_nearest, wrap_pad


def _rot(pitch, roll, cam):
    A = cv2.getRotationMatrix2D((cam.cx, cam.cy), math.degrees(roll), 1.0)
    A[1, 2] += cam.f * pitch
    return A


def test_shake_affine_is_opencv_rotation_plus_pitch_shift():
    env = JackalLaneEnv(road="oval")
    env.reset(seed=0)
    env.sim.shake = (0.012, -0.02)
    np.testing.assert_allclose(env.sim._shake_affine(), _rot(0.012, -0.02, env.sim.camera),
                               atol=1e-9)
    env.sim.shake = (0.0, 0.0)
    assert env.sim._shake_affine() is None


@pytest.mark.parametrize("inner", [False, True])
def test_sample_affine_is_conjugated_sensor_affine(inner):
    grid = PixelGrid.policy(JACKAL_CAMERA, JACKAL_CROP, 2, margin=(5, 3))
    A = _rot(0.02, 0.015, JACKAL_CAMERA)
    S = np.array([[grid.du, 0, grid.u0], [0, grid.dv, grid.v0], [0, 0, 1.0]])
    M = (np.linalg.inv(S) @ np.vstack([A, [0, 0, 1]]) @ S)[:2]
    if inner:  # destination index q is full index q + (cols 3, rows 5)
        M = (np.vstack([M, [0, 0, 1]]) @ np.array([[1, 0, 3], [0, 1, 5], [0, 0, 1.0]]))[:2]
    np.testing.assert_allclose(grid.sample_affine(A, inner=inner), M, atol=1e-9)


@pytest.mark.parametrize("cam,crop", [(JACKAL_CAMERA, JACKAL_CROP), (TORCS_CAMERA, TORCS_CROP)])
def test_shake_margin_keeps_the_largest_shake_inside_the_grid(cam, crop):
    clip = 0.03
    mv, mu = shake_margin(cam, crop, 2, clip)
    grid = PixelGrid.policy(cam, crop, 2, margin=(mv, mu))
    h, w = grid.shape
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1]], float).T
    worst = 0.0
    for pitch in (-clip, clip):
        for roll in (-clip, clip):
            src = grid.sample_affine(_rot(pitch, roll, cam), inner=True) @ corners
            fw, fh = w + 2 * mu, h + 2 * mv
            assert (src[0] >= 0).all() and (src[0] <= fw - 1).all()
            assert (src[1] >= 0).all() and (src[1] <= fh - 1).all()
            worst = max(worst, src[1].max() - (fh - 1), -src[1].min())
    # and the margin is not wasteful: the worst shake uses all but the bilinear sample + 1
    assert worst > -2.0


def test_row_band_render_equals_rendering_every_row():
    """Rows above the horizon are filled with the background instead of sampled: same image."""
    env = TorcsLikeEnv(roads=["wheel-2"])
    env.reset(seed=0)
    sim = env.sim
    grid = PixelGrid.sensor(sim.camera)
    assert 0 < grid.band.stop - grid.band.start < grid.shape[0]  # the horizon is in view
    r = sim._gray
    x, y, yaw = sim.pose
    maps = cv2.transform(grid.xy, r.affine(x, y, yaw))
    full = cv2.remap(r.texture, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=r.background)
    np.testing.assert_array_equal(r.render(grid, x, y, yaw), full)


def test_bgra_colour_sampling_equals_three_channel_remap():
    env = JackalLaneEnv(road="complex-D")
    env.reset(seed=0)
    r = env.sim._color
    grid = PixelGrid.policy(env.sim.camera, env.sim.crop, 2)
    x, y, yaw = env.sim.pose
    maps = cv2.transform(grid.xy, r.affine(x, y, yaw))
    ref = cv2.remap(r.texture, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=r.background)
    np.testing.assert_array_equal(r.render(grid, x, y, yaw), ref)


def test_finish_is_saturated_gain_plus_noise():
    env = JackalLaneEnv(road="oval", effects=ImageEffects(noise_std=16.0))
    env.reset(seed=0)
    sim = env.sim
    sim.gain = 1.3
    img = np.tile(np.arange(0, 240, 2, dtype=np.uint8), (60, 1))
    state = sim.rng.bit_generator.state
    out = sim._finish(img, to_policy=True)
    sim.rng.bit_generator.state = state
    k = int(sim.rng.random() * 32 * 32)
    dy, dx = divmod(k, 32)
    noise = sim._noise_bank(img.shape, True)[dy:dy + 60, dx:dx + 120].astype(float) - _NOISE_BIAS
    ref = np.clip(np.round(1.3 * img + noise), 0, 255)
    assert np.abs(out - ref).max() <= 1  # OpenCV rounds half to even
    assert (out == 255).any()  # saturates
    bank = sim._noise_bank(img.shape, True).astype(float) - _NOISE_BIAS
    assert bank.std() == pytest.approx(16.0 / 8, rel=0.02)  # policy noise: sensor std / 8


def test_window_nearest_equals_brute_force_window():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 2))
    for window in (3, 10, 30):
        padded = wrap_pad(pts, window)
        for prev in (0, 2, 25, 48, 49):
            x, y = rng.normal(size=2)
            cand = np.arange(prev - window, prev + window + 1) % len(pts)
            want = cand[((pts[cand] - (x, y)) ** 2).sum(1).argmin()]
            if 2 * window + 1 >= len(pts):
                want = ((pts - (x, y)) ** 2).sum(1).argmin()
            assert window_nearest(pts, padded, window, prev, x, y) == want


def test_policy_sampling_option():
    with pytest.raises(ValueError, match="policy_sampling"):
        JackalLaneEnv(road="oval", policy_sampling="cubic")
    a = JackalLaneEnv(road="oval", policy_sampling="linear", effects=ImageEffects.none())
    b = JackalLaneEnv(road="oval", policy_sampling="nearest", effects=ImageEffects.none())
    oa, _ = a.reset(seed=0)
    ob, _ = b.reset(seed=0)
    d = np.abs(oa["pixels"].astype(int) - ob["pixels"]).mean()
    assert 0 < d < 3  # same scene, different texture lookup
