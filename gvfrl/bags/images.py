"""Camera frames -> the gray policy image (appendix: crop, top-crop, downsample, gray).

Two paths with the same result (within about 0.1 gray level mean absolute difference):

* :func:`preprocess_reference` / :func:`decode_reference`: the straightforward path: decode
  the JPEG at full resolution in colour, ``cvtColor`` to gray, crop, ``resize`` INTER_AREA.
* :func:`decode_fast`: libjpeg's scaled decoding straight to gray at 1/r resolution
  (``cv2.IMREAD_REDUCED_GRAYSCALE_r``: fewer IDCT outputs, no chroma), then the crop on the
  reduced grid and INTER_AREA for the remaining factor/r. ``r`` is the largest of 8, 4, 2, 1
  that divides the crop's offsets and sizes (paper defaults: r = 2, since the crop starts at
  row 330); a forced larger ``r`` shifts by the sub-pixel remainder (bilinear).

The JPEG's gray (its Y channel) and OpenCV's BGR2GRAY use the same BT.601 weights.
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import ImageConfig

__all__ = [
    "crop_box",
    "auto_reduce",
    "preprocess_reference",
    "decode_reference",
    "decode_fast",
    "decode_compressed",
    "image_msg_to_gray",
]

_REDUCED = {1: cv2.IMREAD_GRAYSCALE, 2: cv2.IMREAD_REDUCED_GRAYSCALE_2,
            4: cv2.IMREAD_REDUCED_GRAYSCALE_4, 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}


def crop_box(cfg: ImageConfig) -> tuple[int, int, int, int]:
    """(x0, y0, w, h) of the crop in full-resolution pixels: centre ``crop_w x crop_h``, less ``top`` rows."""
    x0 = (cfg.width - cfg.crop_w) // 2
    y0 = (cfg.height - cfg.crop_h) // 2 + cfg.top
    return x0, y0, cfg.crop_w, cfg.crop_h - cfg.top


def auto_reduce(cfg: ImageConfig) -> int:
    """The decode scale r: ``cfg.reduce`` or the largest r in (8, 4, 2, 1) keeping the crop exact."""
    if cfg.reduce:
        r = cfg.reduce
        while r > 1 and cfg.factor % r:
            r //= 2
        return r
    x0, y0, w, h = crop_box(cfg)
    for r in (8, 4, 2, 1):
        if r <= cfg.factor and cfg.factor % r == 0 and all(v % r == 0 for v in (x0, y0, w, h, cfg.width, cfg.height)):
            return r
    return 1


def _shape_error(got, cfg: ImageConfig) -> ValueError:
    return ValueError(f"frame is {got[1]}x{got[0]}, image config expects {cfg.width}x{cfg.height}")


def preprocess_reference(frame: np.ndarray, cfg: ImageConfig) -> np.ndarray:
    """Full-resolution frame ((H, W, 3) BGR or (H, W) gray uint8) -> (rows, cols) gray uint8."""
    if frame.shape[:2] != (cfg.height, cfg.width):
        raise _shape_error(frame.shape, cfg)
    gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    x0, y0, w, h = crop_box(cfg)
    rows, cols = cfg.out_hw
    return cv2.resize(gray[y0:y0 + h, x0:x0 + w], (cols, rows), interpolation=cv2.INTER_AREA)


def decode_reference(data, cfg: ImageConfig) -> np.ndarray:
    """JPEG/PNG bytes -> policy image, the straightforward way (full colour decode first)."""
    frame = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if frame is None:
        raise ValueError("cannot decode the compressed image")
    return preprocess_reference(frame, cfg)


def decode_fast(data, cfg: ImageConfig, reduce: int | None = None) -> np.ndarray:
    """JPEG bytes -> policy image via libjpeg's scaled gray decoding (see module docstring)."""
    r = reduce or auto_reduce(cfg)
    g = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), _REDUCED[r])
    if g is None:
        raise ValueError("cannot decode the compressed image")
    if g.shape[:2] != (-(-cfg.height // r), -(-cfg.width // r)):
        raise _shape_error((g.shape[0] * r, g.shape[1] * r), cfg)
    x0, y0, w, h = crop_box(cfg)
    rows, cols = cfg.out_hw
    wr, hr = w // r, h // r
    if x0 % r or y0 % r or w % r or h % r:
        m = np.float32([[1, 0, -x0 / r], [0, 1, -y0 / r]])
        crop = cv2.warpAffine(g, m, (wr, hr), flags=cv2.INTER_LINEAR)
    else:
        crop = g[y0 // r:y0 // r + hr, x0 // r:x0 // r + wr]
    if crop.shape == (rows, cols):
        return np.ascontiguousarray(crop)
    return cv2.resize(crop, (cols, rows), interpolation=cv2.INTER_AREA)


def decode_compressed(data, cfg: ImageConfig) -> np.ndarray:
    """``sensor_msgs/CompressedImage`` data -> policy image (fast or reference path per config)."""
    return decode_fast(data, cfg) if cfg.fast else decode_reference(data, cfg)


def image_msg_to_gray(msg, cfg: ImageConfig) -> np.ndarray:
    """``sensor_msgs/Image`` (mono8, bgr8, rgb8, bgra8, rgba8) -> policy image."""
    enc = msg.encoding.lower()
    ch = {"mono8": 1, "8uc1": 1, "bgr8": 3, "rgb8": 3, "8uc3": 3, "bgra8": 4, "rgba8": 4}.get(enc)
    if ch is None:
        raise ValueError(f"unsupported image encoding {msg.encoding!r}")
    buf = np.asarray(msg.data, dtype=np.uint8)
    img = buf.reshape(msg.height, msg.step)[:, : msg.width * ch].reshape(msg.height, msg.width, ch)
    if ch == 1:
        gray = img[..., 0]
    else:
        code = {"rgb8": cv2.COLOR_RGB2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY, "rgba8": cv2.COLOR_RGBA2GRAY}
        gray = cv2.cvtColor(np.ascontiguousarray(img), code.get(enc, cv2.COLOR_BGR2GRAY))
    return preprocess_reference(gray, cfg)
