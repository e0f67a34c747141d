"""Absolute camera geometry against the camera's own definition (gvfrl/sim/camera.py).

The render tests elsewhere compare render paths that share one ground-projection grid, so a
camera that saw the world mirrored (or pitched the wrong way) would pass them. Here the
expected pixel of a ground point is derived independently, by *forward* projection from the
definition in ``CameraModel``'s docstring (lens ``mount_height`` m above the floor and
``mount_x`` m ahead of the reference point, tilted down by ``pitch`` rad, pinhole focal
length ``f`` px, division-model distortion ``p_u = p_d / (1 + k1 |p_d|^2)``, pixel centres at
integers, ``cx = (width - 1) / 2``), and compared with what the simulator renders: a white
disk painted on a black floor at a known place relative to the vehicle, for both worlds and
both render paths (sensor frame and policy image).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from gvfrl.envs.camera_sim import CameraSim, ImageEffects
from gvfrl.sim.camera import (JACKAL_CAMERA, JACKAL_CROP, TORCS_CAMERA, TORCS_CROP, CameraModel,
                              CropSpec, PixelGrid, Renderer, preprocess)
from gvfrl.sim.vehicles import Car, CarParams, Jackal
from gvfrl.sim.worlds import World, load_world

FLOOR, MARK = 20, 250  # gray levels of the floor and of the painted disk


def project(cam: CameraModel, X, Y):
    """Sensor pixel (u, v) (px) seeing the ground point (X fwd, Y left) m, vehicle frame.

    Camera axes in the vehicle frame (X fwd, Y left, Z up): optical axis
    (cos p, 0, -sin p), image right (0, -1, 0), image down (-sin p, 0, -cos p). The division
    model is inverted in closed form: r_u = r_d / (1 + k1 r_d^2) gives
    r_d = (1 - sqrt(1 - 4 k1 r_u^2)) / (2 k1 r_u). Works elementwise on arrays.
    """
    p = cam.pitch
    P = np.stack(np.broadcast_arrays(np.asarray(X, np.float64) - cam.mount_x,
                                     np.asarray(Y, np.float64), -cam.mount_height), -1)
    fwd = np.array([math.cos(p), 0.0, -math.sin(p)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.array([-math.sin(p), 0.0, -math.cos(p)])
    z = P @ fwd
    assert np.all(z > 0), "point behind the camera"
    xu, yu = (P @ right) / z, (P @ down) / z
    ru = np.hypot(xu, yu)
    k = cam.k1
    safe = np.where(ru > 0, ru, 1.0)
    rd = (1 - np.sqrt(1 - 4 * k * safe * safe)) / (2 * k * safe) if k else safe
    s = np.where(ru > 0, rd / safe, 1.0)
    return cam.cx + cam.f * xu * s, cam.cy + cam.f * yu * s


def image_centroid(cam: CameraModel, X: float, Y: float, ax: float, ay: float, n: int = 120):
    """Sensor-frame centroid (u, v) of the image of the ellipse centred at (X, Y) with
    semi-axes ``ax`` (along X) and ``ay`` (along Y), m: the forward projection of its points
    weighted by the area the projection gives them (|det| of its Jacobian, by central
    differences): the image of a large or near disk is not centred on the image of its
    centre."""
    t = (np.arange(n) + 0.5) / n * 2 - 1
    gx, gy = np.meshgrid(t, t)
    inside = gx ** 2 + gy ** 2 <= 1
    Xs, Ys = X + ax * gx[inside], Y + ay * gy[inside]
    h = 1e-4
    ux1, vx1 = project(cam, Xs + h, Ys)
    ux0, vx0 = project(cam, Xs - h, Ys)
    uy1, vy1 = project(cam, Xs, Ys + h)
    uy0, vy0 = project(cam, Xs, Ys - h)
    area = np.abs((ux1 - ux0) * (vy1 - vy0) - (uy1 - uy0) * (vx1 - vx0))
    u, v = project(cam, Xs, Ys)
    return float((u * area).sum() / area.sum()), float((v * area).sum() / area.sum())


def to_policy(crop: CropSpec, cam: CameraModel, u: float, v: float) -> tuple[float, float]:
    """Policy-image coordinates (col, row) of sensor point (u, v), from the appendix's crop:
    centre crop_w x crop_h, drop the top ``top`` rows, policy pixel j averages sensor columns
    u0 + j * factor ... u0 + (j + 1) * factor - 1."""
    u0 = (cam.width - crop.crop_w) / 2
    v0 = (cam.height - crop.crop_h) / 2 + crop.top
    return (u - u0 + 0.5) / crop.factor - 0.5, (v - v0 + 0.5) / crop.factor - 0.5


# camera, crop, texture resolution (m/texel), ellipses (X, Y, ax, ay) in the vehicle frame (m);
# the TORCS-like camera looks far and flat, so its ellipses are long along X
WORLDS = {
    "jackal": (JACKAL_CAMERA, JACKAL_CROP, 0.002,
               [(0.9, 0.25, 0.05, 0.04), (1.3, -0.35, 0.06, 0.05), (0.7, 0.0, 0.04, 0.04)]),
    "torcs": (TORCS_CAMERA, TORCS_CROP, 0.04,
              [(14.0, 4.0, 3.0, 1.2), (18.0, -5.0, 5.0, 2.0), (11.0, 0.0, 2.0, 1.0)]),
}
POSE = (3.0, -2.0, 0.7)  # vehicle pose in the world (m, m, rad): not the identity on purpose


def _vehicle_to_world(X, Y, pose=POSE):
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * X - s * Y, y + s * X + c * Y


def make_sim(world: str, ellipses, **kw) -> CameraSim:
    """A CameraSim on a black floor with white ellipses (X, Y, ax, ay) given in the vehicle
    frame, the vehicle at :data:`POSE`, image effects off."""
    cam, crop, res, _ = WORLDS[world]
    base = load_world(world, "oval" if world == "jackal" else "forza")
    far = 1.5 * max(math.hypot(X, Y) + ax for X, Y, ax, _ in ellipses) + 1.0  # beyond: floor
    x0, y1 = POSE[0] - far, POSE[1] + far
    n = int(2 * far / res)
    gray = np.full((n, n), FLOOR, np.uint8)
    t = np.linspace(0, 2 * math.pi, 200, endpoint=False)
    for X, Y, ax, ay in ellipses:
        wx, wy = _vehicle_to_world(X + ax * np.cos(t), Y + ay * np.sin(t))
        px = np.stack([(wx - x0) / res - 0.5, (y1 - wy) / res - 0.5], 1)  # World's convention
        cv2.fillPoly(gray, [np.round(px * 16).astype(np.int32)], MARK, cv2.LINE_AA, 4)
    color = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR) if world == "jackal" else None
    w = World(base.spec, base.road, color, gray, x0, y1, res)
    vehicle = Jackal() if world == "jackal" else Car(CarParams())
    sim = CameraSim(w, vehicle, cam, crop, effects=ImageEffects.none(), actuation_noise=False,
                    background=FLOOR, **kw)
    vehicle.reset(*POSE)
    return sim


def blob_centroid(img: np.ndarray) -> tuple[float, float]:
    """Intensity-weighted centroid (col, row) of what is brighter than the floor."""
    g = img if img.ndim == 2 else img[..., 1]
    w = np.clip(g.astype(np.float64) - FLOOR, 0, None)
    assert w.sum() > 0, "the ellipse is not in view"
    rows, cols = np.indices(g.shape)
    return float((w * cols).sum() / w.sum()), float((w * rows).sum() / w.sum())


@pytest.mark.parametrize("cam", [JACKAL_CAMERA, TORCS_CAMERA], ids=["jackal", "torcs"])
def test_centre_pixel_sees_the_ground_at_height_over_tan_pitch(cam):
    """The optical axis, tilted down by ``pitch`` from ``mount_height``, meets the floor
    ``mount_height / tan(pitch)`` ahead of the lens, on the vehicle's centreline."""
    expect = (cam.mount_x + cam.mount_height / math.tan(cam.pitch), 0.0)
    grid = PixelGrid(cam, np.array([cam.cx, cam.cx + 1.0]), np.array([cam.cy, cam.cy + 1.0]))
    np.testing.assert_allclose(grid.xy[0, 0], expect, atol=1e-5)
    np.testing.assert_allclose(project(cam, *expect), (cam.cx, cam.cy), atol=1e-9)
    # one pixel to the right of the centre sees a point to the vehicle's right (Y < 0)
    assert grid.xy[0, 1, 1] < 0
    # one pixel lower sees the floor closer to the vehicle
    assert grid.xy[1, 0, 0] < grid.xy[0, 0, 0]


@pytest.mark.parametrize("world", list(WORLDS))
def test_pixel_grid_inverts_the_forward_projection(world):
    """PixelGrid's ground point of the (sub)pixel the forward model predicts is the point."""
    cam = WORLDS[world][0]
    for X, Y, _, _ in WORLDS[world][3]:
        u, v = project(cam, X, Y)
        grid = PixelGrid(cam, np.array([u, u + 1.0]), np.array([v, v + 1.0]))
        np.testing.assert_allclose(grid.xy[0, 0], (X, Y), rtol=1e-5, atol=1e-5 * X)


@pytest.mark.parametrize("world", list(WORLDS))
def test_sensor_frame_shows_a_ground_point_at_its_predicted_pixel(world):
    cam = WORLDS[world][0]
    for X, Y, ax, ay in WORLDS[world][3]:
        frame = make_sim(world, [(X, Y, ax, ay)]).render_sensor()
        assert frame.shape == (cam.height, cam.width, 3)
        u, v = project(cam, X, Y)
        assert frame[round(float(v)), round(float(u)), 1] == MARK  # the centre's pixel: on it
        eu, ev = image_centroid(cam, X, Y, ax, ay)
        cu, cv = blob_centroid(frame)
        # one sample per pixel aliases a small blob's centroid: up to 0.25 px measured
        assert abs(cu - eu) < 0.4 and abs(cv - ev) < 0.4, ((X, Y), (eu, ev), (cu, cv))


@pytest.mark.parametrize("sampling", ["nearest", "linear"])
@pytest.mark.parametrize("world", list(WORLDS))
def test_policy_image_shows_a_ground_point_at_its_predicted_pixel(world, sampling):
    cam, crop = WORLDS[world][:2]
    for X, Y, ax, ay in WORLDS[world][3]:
        img = make_sim(world, [(X, Y, ax, ay)], policy_sampling=sampling).render_policy()
        assert img.shape[::-1] == crop.out_size()
        ej, ei = to_policy(crop, cam, *image_centroid(cam, X, Y, ax, ay))
        cj, ci = blob_centroid(img)
        # supersampled 2x2 per pixel: up to 0.2 px of aliasing measured
        assert abs(cj - ej) < 0.25 and abs(ci - ei) < 0.25, ((X, Y), (ej, ei), (cj, ci))


@pytest.mark.parametrize("world", list(WORLDS))
def test_object_on_the_left_appears_in_the_left_half(world):
    """An ellipse left of the vehicle (Y > 0) is in the left half of both images; the same
    ellipse on the right (Y < 0) in the right half, at the mirrored column."""
    cam, crop = WORLDS[world][:2]
    X, Y, ax, ay = WORLDS[world][3][0]
    assert Y > 0
    w_policy = crop.out_size()[0]
    left = make_sim(world, [(X, Y, ax, ay)])
    right = make_sim(world, [(X, -Y, ax, ay)])
    ul, _ = blob_centroid(left.render_sensor())
    ur, _ = blob_centroid(right.render_sensor())
    assert ul < cam.cx < ur
    # the pixel grid is symmetric about cx, so the two images are mirrors (up to the texture)
    assert (ul + ur) / 2 == pytest.approx(cam.cx, abs=0.1)
    jl, _ = blob_centroid(left.render_policy())
    jr, _ = blob_centroid(right.render_policy())
    assert jl < (w_policy - 1) / 2 < jr
    assert (jl + jr) / 2 == pytest.approx((w_policy - 1) / 2, abs=0.05)


@pytest.mark.parametrize("sign", [1, -1])
@pytest.mark.parametrize("world", list(WORLDS))
def test_pitch_shake_sees_the_crop_shifted_by_f_times_pitch(world, sign):
    """A camera shake of pitch d rad (and no roll) shifts the sensor image by f d px
    (``CameraSim._shake_affine``: the image row v shows what row v + f d shows unshaken). With
    f d a whole number of policy pixels, the shaken policy image is the unshaken policy image
    of the crop moved f d px down (lower rows: nearer floor), pixel for pixel."""
    cam, crop = WORLDS[world][:2]
    base = load_world(world, "oval" if world == "jackal" else "forza")
    shift = sign * crop.factor  # sensor px: one policy row
    # the same-sized crop, ``shift`` px lower: its region starts at v0 + shift
    moved = CropSpec(crop.crop_w, crop.crop_h + 2 * shift, crop.top + 2 * shift, crop.factor)
    assert moved.region(cam)[1] == crop.region(cam)[1] + shift and moved.out_size() == crop.out_size()

    def sim(c):
        vehicle = Jackal() if world == "jackal" else Car(CarParams())
        s = CameraSim(base, vehicle, cam, c, effects=ImageEffects.none(), actuation_noise=False)
        s.reset(np.random.default_rng(0), s=3.0, offset=0.05, heading=0.1)
        return s

    shaken = sim(crop)
    shaken.shake = (shift / cam.f, 0.0)
    img = shaken.render_policy()
    ref = sim(moved).render_policy()
    np.testing.assert_array_equal(img, ref)
    assert not np.array_equal(img, sim(crop).render_policy())  # the shake did move the image


def test_sample_affine_default_destination_is_the_full_grid():
    grid = PixelGrid.policy(JACKAL_CAMERA, JACKAL_CROP, 2, margin=(5, 3))
    A = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, -3.0]])
    np.testing.assert_array_equal(grid.sample_affine(A), grid.sample_affine(A, inner=False))
    assert not np.array_equal(grid.sample_affine(A), grid.sample_affine(A, inner=True))


@pytest.mark.parametrize("world", list(WORLDS))
def test_preprocess_is_the_appendix_crop_and_block_average(world):
    """preprocess(frame): centre crop crop_w x crop_h, drop the top ``top`` rows, average
    factor x factor blocks, BGR -> gray (0.299 R + 0.587 G + 0.114 B), by hand on a random
    frame (+-1 gray level: OpenCV rounds twice)."""
    cam, crop = WORLDS[world][:2]
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (cam.height, cam.width, 3), dtype=np.uint8)
    r0 = (cam.height - crop.crop_h) // 2 + crop.top
    c0 = (cam.width - crop.crop_w) // 2
    roi = frame[r0:r0 + crop.crop_h - crop.top, c0:c0 + crop.crop_w].astype(np.float64)
    f = crop.factor
    h, w = roi.shape[0] // f, roi.shape[1] // f
    blocks = roi.reshape(h, f, w, f, 3).mean((1, 3))
    expect = blocks @ np.array([0.114, 0.587, 0.299])  # BGR weights
    out = preprocess(frame, crop)
    assert out.shape == (h, w) == crop.out_size()[::-1] and out.dtype == np.uint8
    assert np.abs(out - expect).max() <= 1.0
    gray = frame[..., 1]  # a gray frame: block averages only
    out_gray = preprocess(gray, crop)
    assert np.abs(out_gray - roi[..., 1].reshape(h, f, w, f).mean((1, 3))).max() <= 0.5 + 1e-9


@pytest.mark.parametrize("world", list(WORLDS))
def test_preprocessed_sensor_frame_shows_a_ground_point_at_its_predicted_pixel(world):
    """The third way to the policy image (the appendix's preprocessing of the sensor frame)
    puts the ellipse where the forward model says."""
    cam, crop = WORLDS[world][:2]
    X, Y, ax, ay = WORLDS[world][3][0]
    img = preprocess(make_sim(world, [(X, Y, ax, ay)]).render_sensor(), crop)
    ej, ei = to_policy(crop, cam, *image_centroid(cam, X, Y, ax, ay))
    cj, ci = blob_centroid(img)
    assert abs(cj - ej) < 0.25 and abs(ci - ei) < 0.25, ((ej, ei), (cj, ci))


@pytest.mark.parametrize("supersample", [1, 2, 3])
@pytest.mark.parametrize("world", list(WORLDS))
def test_policy_grid_samples_the_centres_of_each_pixels_sub_blocks(world, supersample):
    """Policy pixel (i, j) averages the sensor block of rows v0 + i f .. v0 + (i + 1) f - 1
    (f = factor); its supersample^2 samples sit at the centres of that block's sub-blocks:
    v0 + i f + (k + 1/2) f / supersample - 1/2 (pixel centres at integers)."""
    cam, crop = WORLDS[world][:2]
    f = crop.factor
    u0 = (cam.width - crop.crop_w) // 2
    v0 = (cam.height - crop.crop_h) // 2 + crop.top
    w, h = crop.crop_w // f, (crop.crop_h - crop.top) // f
    sub = (np.arange(supersample) + 0.5) * f / supersample - 0.5
    us = (u0 + f * np.arange(w)[:, None] + sub).reshape(-1)
    vs = (v0 + f * np.arange(h)[:, None] + sub).reshape(-1)
    grid = PixelGrid.policy(cam, crop, supersample)
    assert grid.shape == (h * supersample, w * supersample)
    assert (grid.u0, grid.v0, grid.du, grid.dv) == pytest.approx(
        (us[0], vs[0], f / supersample, f / supersample))
    np.testing.assert_allclose(grid.xy, PixelGrid(cam, us, vs).xy, rtol=1e-6)


def test_margin_extends_the_grid_with_the_same_spacing():
    """``margin=(rows, cols)``: the full grid is the grid of the sample positions extended by
    that many samples of the same spacing on each side; the inner part is the plain grid."""
    cam = JACKAL_CAMERA
    us, vs = 500.0 + 4.0 * np.arange(30), 400.0 + 4.0 * np.arange(20)
    mv, mu = 3, 5
    grid = PixelGrid(cam, us, vs, margin=(mv, mu))
    us_full = 500.0 + 4.0 * np.arange(-mu, 30 + mu)
    vs_full = 400.0 + 4.0 * np.arange(-mv, 20 + mv)
    np.testing.assert_array_equal(grid.xy_full, PixelGrid(cam, us_full, vs_full).xy)
    np.testing.assert_array_equal(grid.xy, PixelGrid(cam, us, vs).xy)
    assert (grid.u0, grid.v0, grid.margin) == (us_full[0], vs_full[0], (mv, mu))
    assert PixelGrid(cam, us, vs, margin=2).margin == (2, 2)
    assert PixelGrid(cam, us, vs).margin == (0, 0)  # the default: no margin


def test_a_grid_that_sees_no_ground_renders_the_background():
    """Rows above the horizon see the background; a grid entirely above it is all
    background."""
    cam = JACKAL_CAMERA
    grid = PixelGrid(cam, np.arange(0.0, 40.0), np.arange(0.0, 10.0))  # the top rows: walls
    assert not grid.valid.any() and grid.band == slice(0, 0)
    r = Renderer(np.full((50, 50), 200, np.uint8), -1.0, 1.0, 0.04, background=77)
    assert (r.render(grid, 0.0, 0.0, 0.0) == 77).all()


def test_colour_render_beyond_the_texture_is_the_background():
    """Floor points off the texture (within max_range) and rays above the floor show the
    background colour, in BGR, for colour textures too."""
    cam = JACKAL_CAMERA
    tex = np.full((20, 20, 3), (200, 150, 100), np.uint8)  # 0.1 m x 0.1 m at 5 mm/texel
    r = Renderer(tex, 0.5, 0.05, 0.005, background=(10, 20, 30))
    grid = PixelGrid.sensor(cam)
    img = r.render(grid, 0.0, 0.0, 0.0)
    X, Y = grid.xy[..., 0], grid.xy[..., 1]
    on = (X > 0.51) & (X < 0.59) & (np.abs(Y) < 0.04)
    off = grid.valid & ((X < 0.45) | (X > 0.65) | (np.abs(Y) > 0.1))
    assert on.any() and off.any()
    assert (img[on] == (200, 150, 100)).all() and (img[off] == (10, 20, 30)).all()
    assert (img[~grid.valid] == (10, 20, 30)).all()
