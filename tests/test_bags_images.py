"""Image preprocessing: the fast reduced-decode path against the straightforward reference."""

import cv2
import numpy as np
import pytest

from gvfrl.bags.config import ImageConfig
from gvfrl.bags.images import auto_reduce, crop_box, decode_fast, decode_reference, image_msg_to_gray, preprocess_reference
from gvfrl.bags.synthetic import synthetic_frame
from gvfrl.sim.camera import preprocess as sim_preprocess


def test_paper_geometry():
    cfg = ImageConfig()
    assert crop_box(cfg) == (480, 330, 960, 480)
    assert cfg.out_hw == (60, 120)
    assert auto_reduce(cfg) == 2  # row 330 is not a multiple of 4


def test_full_hd_fast_path_within_one_gray_level():
    cfg = ImageConfig()
    frame = synthetic_frame(3, cfg)
    ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])
    data = buf.tobytes()
    ref = decode_reference(data, cfg)
    fast = decode_fast(data, cfg)
    assert ref.shape == fast.shape == (60, 120) and fast.dtype == np.uint8
    assert np.abs(ref.astype(float) - fast).mean() <= 1.0
    # forced 1/8 decode with a sub-pixel shift stays close as well
    assert np.abs(ref.astype(float) - decode_fast(data, cfg, reduce=8)).mean() <= 1.5
    # the reference equals the simulator's preprocessing of the decoded frame (gray first vs last)
    dec = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert np.abs(ref.astype(float) - sim_preprocess(dec)).mean() <= 0.6
    with pytest.raises(ValueError, match="expects 1920x1080"):
        decode_fast(cv2.imencode(".jpg", frame[:540])[1].tobytes(), cfg)


class _Img:
    def __init__(self, img, enc):
        self.height, self.width = img.shape[:2]
        self.encoding = enc
        ch = 1 if img.ndim == 2 else img.shape[2]
        self.step = self.width * ch + 8  # padded rows
        buf = np.zeros((self.height, self.step), np.uint8)
        buf[:, : self.width * ch] = img.reshape(self.height, -1)
        self.data = buf.reshape(-1)


def test_raw_image_messages():
    cfg = ImageConfig(width=384, height=216, crop_w=192, crop_h=108, top=12, factor=2)
    bgr = synthetic_frame(1, cfg)
    ref = preprocess_reference(bgr, cfg)
    np.testing.assert_array_equal(image_msg_to_gray(_Img(bgr, "bgr8"), cfg), ref)
    np.testing.assert_array_equal(image_msg_to_gray(_Img(bgr[..., ::-1].copy(), "rgb8"), cfg), ref)
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    np.testing.assert_array_equal(image_msg_to_gray(_Img(gray, "mono8"), cfg), preprocess_reference(gray, cfg))
    with pytest.raises(ValueError, match="unsupported image encoding 'yuv422'"):
        image_msg_to_gray(_Img(gray, "yuv422"), cfg)
