"""Camera frames -> the gray policy image (appendix: crop, top-crop, downsample, gray), with
an integrity check of every frame.

Two paths with the same result (within about 0.1 gray level mean absolute difference):

* :func:`preprocess_reference` / :func:`decode_reference`: the straightforward path: decode
  the JPEG at full resolution in colour, ``cvtColor`` to gray, crop, ``resize`` INTER_AREA.
* :func:`decode_fast`: libjpeg's scaled decoding straight to gray at 1/r resolution
  (``cv2.IMREAD_REDUCED_GRAYSCALE_r``: fewer IDCT outputs, no chroma), then the crop on the
  reduced grid and INTER_AREA for the remaining factor/r. ``r`` is the largest of 8, 4, 2, 1
  that divides the crop's offsets and sizes (paper defaults: r = 2, since the crop starts at
  row 330); a forced larger ``r`` shifts by the sub-pixel remainder (bilinear).

The JPEG's gray (its Y channel) and OpenCV's BGR2GRAY use the same BT.601 weights.

Both OpenCV paths are *unchecked*: libjpeg's "corrupt data" warnings (a truncated or damaged
entropy-coded segment) only reach stderr and OpenCV returns a partly grey image. The pipeline
therefore decodes through :func:`decode_compressed`, which checks every frame:

* JPEG: the structure (SOI marker first, EOI marker last) and a *strict* libjpeg-turbo decode
  (``simplejpeg.decode_jpeg(..., strict=True)``: any libjpeg warning is an error), to gray
  with the same DCT scaling as :func:`decode_fast` (:func:`decode_checked`, pixel-identical to
  it), or in colour at full resolution for the reference path (``image.fast=false``);
* PNG: the signature, the final IEND chunk, and libpng's chunk CRCs (checked while decoding);
* raw ``sensor_msgs/Image``: the encoding, ``step >= width * channels`` and
  ``step * height == len(data)`` (:func:`image_msg_to_gray`).

A frame failing a check raises :class:`FrameError` (a ValueError); a frame of another size than
the config's a plain ValueError. A JPEG has no checksum: damage that still decodes as valid
Huffman codes and ends at the right place cannot be detected (docs/bags.md, "Integrity").
"""

from __future__ import annotations

import cv2
import numpy as np
import simplejpeg

from .config import ImageConfig

__all__ = [
    "crop_box",
    "auto_reduce",
    "preprocess_reference",
    "decode_reference",
    "decode_fast",
    "decode_checked",
    "decode_compressed",
    "FrameError",
    "check_jpeg_structure",
    "check_png_structure",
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


class FrameError(ValueError):
    """A camera frame whose data is corrupt or malformed (fails an integrity check)."""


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
    """JPEG/PNG bytes -> policy image, the straightforward way (full colour decode first; unchecked)."""
    frame = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if frame is None:
        raise FrameError("cannot decode the compressed image")
    return preprocess_reference(frame, cfg)


def _crop_scaled(g: np.ndarray, r: int, cfg: ImageConfig) -> np.ndarray:
    """A gray frame decoded at 1/r scale -> the policy image (crop on the reduced grid, resize)."""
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


def decode_fast(data, cfg: ImageConfig, reduce: int | None = None) -> np.ndarray:
    """JPEG bytes -> policy image via OpenCV's scaled gray decoding (see module docstring).

    Unchecked (corrupt data decodes to a partly grey image): the benchmark's baseline and the
    PNG path's decoder, not the pipeline's JPEG path (that is :func:`decode_checked`).
    """
    r = reduce or auto_reduce(cfg)
    g = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), _REDUCED[r])
    if g is None:
        raise FrameError("cannot decode the compressed image")
    return _crop_scaled(g, r, cfg)


_SOI, _EOI = b"\xff\xd8", b"\xff\xd9"
_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def check_jpeg_structure(data) -> None:
    """FrameError unless ``data`` starts with the SOI marker and ends with the EOI marker
    (a truncated JPEG lacks its EOI); zero bytes after the EOI (padding some camera drivers
    add) are allowed."""
    b = memoryview(data).cast("B")
    if len(b) < 4 or bytes(b[:2]) != _SOI:
        raise FrameError(f"not a JPEG: no SOI marker at the start ({len(b)} bytes)")
    end = bytes(b[-2:])
    if end != _EOI and end[-1:] == b"\x00":
        end = bytes(b).rstrip(b"\x00")[-2:]
    if end != _EOI:
        raise FrameError(f"truncated JPEG: no EOI marker at the end ({len(b)} bytes)")


def check_png_structure(data) -> None:
    """FrameError unless ``data`` has the PNG signature and ends with the IEND chunk."""
    b = bytes(memoryview(data).cast("B")[:8])
    if b != _PNG_SIG:
        raise FrameError("not a PNG: bad signature")
    if bytes(memoryview(data).cast("B")[-12:]) != _PNG_IEND:
        raise FrameError("truncated PNG: no IEND chunk at the end")


def _strict_jpeg(data, colorspace: str, min_hw: tuple[int, int] = (0, 0)) -> np.ndarray:
    try:
        return simplejpeg.decode_jpeg(data, colorspace=colorspace, min_height=min_hw[0], min_width=min_hw[1],
                                      strict=True)
    except ValueError as err:
        raise FrameError(f"corrupt JPEG data ({err})") from None


def _jpeg_size(data) -> tuple[int, int]:
    try:
        h, w, _, _ = simplejpeg.decode_jpeg_header(data)
    except ValueError as err:
        raise FrameError(f"corrupt JPEG header ({err})") from None
    return h, w


def decode_checked(data, cfg: ImageConfig, reduce: int | None = None) -> np.ndarray:
    """JPEG bytes -> policy image through a strict libjpeg-turbo decode (simplejpeg) straight to
    gray at 1/r scale: the same pixels as :func:`decode_fast`, but a frame with corrupt data,
    a truncated frame or one without SOI/EOI markers raises :class:`FrameError`."""
    check_jpeg_structure(data)
    h, w = _jpeg_size(data)
    if (h, w) != (cfg.height, cfg.width):
        raise _shape_error((h, w), cfg)
    r = reduce or auto_reduce(cfg)
    g = _strict_jpeg(data, "GRAY", (-(-h // r), -(-w // r)))
    return _crop_scaled(g[..., 0], r, cfg)


def _decode_checked_reference(data, cfg: ImageConfig) -> np.ndarray:
    """The reference path with the integrity check: strict full-resolution colour decode."""
    check_jpeg_structure(data)
    h, w = _jpeg_size(data)
    if (h, w) != (cfg.height, cfg.width):
        raise _shape_error((h, w), cfg)
    return preprocess_reference(_strict_jpeg(data, "BGR"), cfg)


def decode_compressed(data, cfg: ImageConfig) -> np.ndarray:
    """``sensor_msgs/CompressedImage`` data -> policy image, checked (module docstring): JPEG
    through the strict decoder (fast or reference path per ``cfg.fast``), PNG through OpenCV
    after the structure check. Raises FrameError (corrupt) or ValueError (wrong size)."""
    head = bytes(memoryview(data).cast("B")[:8])
    if head[:2] == _SOI:
        return decode_checked(data, cfg) if cfg.fast else _decode_checked_reference(data, cfg)
    if head == _PNG_SIG:
        check_png_structure(data)
        return decode_fast(data, cfg) if cfg.fast else decode_reference(data, cfg)
    raise FrameError(f"neither a JPEG nor a PNG (first bytes {head.hex()})")


_CHANNELS = {"mono8": 1, "8uc1": 1, "bgr8": 3, "rgb8": 3, "8uc3": 3, "bgra8": 4, "rgba8": 4}


def image_msg_to_gray(msg, cfg: ImageConfig) -> np.ndarray:
    """``sensor_msgs/Image`` (mono8, bgr8, rgb8, bgra8, rgba8) -> policy image.

    Checked: a known encoding, ``step >= width * channels``, ``step * height == len(data)``
    (FrameError otherwise) and the configured size (ValueError)."""
    enc = str(msg.encoding).lower()
    ch = _CHANNELS.get(enc)
    if ch is None:
        raise FrameError(f"unsupported image encoding {msg.encoding!r}")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.asarray(msg.data, dtype=np.uint8)
    if step < w * ch:
        raise FrameError(f"raw image step {step} < width {w} x {ch} channels ({enc})")
    if step * h != buf.size:
        raise FrameError(f"raw image data is {buf.size} bytes, step {step} x height {h} = {step * h}")
    if (h, w) != (cfg.height, cfg.width):
        raise _shape_error((h, w), cfg)
    img = buf.reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if ch == 1:
        gray = img[..., 0]
    else:
        code = {"rgb8": cv2.COLOR_RGB2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY, "rgba8": cv2.COLOR_RGBA2GRAY}
        gray = cv2.cvtColor(np.ascontiguousarray(img), code.get(enc, cv2.COLOR_BGR2GRAY))
    return preprocess_reference(gray, cfg)
