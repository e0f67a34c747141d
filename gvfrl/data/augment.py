"""Image augmentations of sampled GVF batches: random shift and photometric jitter.

Pure, device-agnostic functions on a batch's images, ``pixels`` and ``("next", "pixels")``
(uint8 or float, (B, C, H, W); Jackal (B, 1, 60, 120)). Every random draw comes from a
``torch.Generator`` that lives on the batch's device, and every operation runs there (no
copy to the host). The horizontal flip is *not* here: it stays the replay's virtual-index
flip (:mod:`gvfrl.data.flip`, :class:`gvfrl.data.OfflineReplay`), because a mirrored
transition needs its own importance ratio rho, computed when it enters the buffer; a flip at
sample time would reuse the unflipped rho. :func:`split_augmentations` maps a config list
such as ``[flip, shift, photometric]`` onto the two.

**Random shift** (DrQ, Kostrikov et al. 2020; DrQ-v2): pad by replicating the border, then
crop a window of the original size at a uniformly random integer offset, i.e. translate the
image by ``dy in [-pad_h, pad_h]``, ``dx in [-pad_w, pad_w]`` px with the border repeated.
DrQ pads 4 px at 84 x 84; scaled per axis (:func:`shift_pad`) that is
``round(4 * 60 / 84) = 3`` px vertically and ``round(4 * 120 / 84) = 6`` px horizontally for
the 60 x 120 Jackal image. (With the Jackal camera's 95 px focal length at policy resolution,
6 px is an apparent yaw of about 0.063 rad and 3 px a pitch of about 0.032 rad, the size of
the simulator's camera shake.)

**Photometric jitter**: per image, a gamma Gamma, a contrast C about mid-gray and a
brightness gain B, applied to ``u = x / max`` (max = 255 for uint8, 1 for float):
``y = clip(B * (0.5 + C * (u^Gamma - 0.5)), 0, 1) * max`` (uint8 rounded). Gamma and C are
log-uniform and B uniform in the ranges of :class:`PhotometricRanges`. For fixed draws the
map is a non-decreasing function of the pixel value (each step is; with C, B, Gamma > 0) and
keeps the value range. On uint8 it is one 256-entry lookup table per image (exact rounding of
the formula; applied by :func:`apply_luts`). The contrast centre is the fixed mid-gray, not
the image mean, so one draw is the same value map for every image it is applied to.

**s and s' (the same draw or not).** Both augmentations apply one draw per transition to s
and to s'. Shift: the GVF target ``sc c' + gamma phi(s')`` bootstraps from s'; with one shift
the pair is what one (displaced) camera sees over one 0.1 s step, so the change from s to s'
is the true motion (a few cm, under a pixel to a few pixels), whereas independent shifts
(DrQ's choice for its Q-targets) would add a spurious jump of up to 2 pad px between the two
frames, larger than most of the motion the target is about. Photometric (our choice): the
lighting it stands for (exposure, lamps, shadows) changes slowly against the 10 Hz control
step (the simulator's per-step brightness drift is 0.5%), so s and s' share it; independent
draws would teach phi(s) to match a target computed under other lighting, which adds
variance to the TD target without describing any real transition. The cumulants (alpha,
beta) and the low-dimensional state are untouched: neither augmentation changes the pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch
from tensordict import TensorDictBase

__all__ = ["AUGMENTATIONS", "BATCH_AUGMENTATIONS", "PhotometricRanges", "shift_pad",
           "shift_images", "draw_shifts", "random_shift", "photometric_images", "apply_luts",
           "draw_photometric", "random_photometric", "augment_batch", "split_augmentations"]

#: every augmentation name a config may list (``algo.gvf.augment``).
AUGMENTATIONS = ("flip", "shift", "photometric")
#: those applied to a sampled batch by :func:`augment_batch` (flip: the replay's).
BATCH_AUGMENTATIONS = ("shift", "photometric")

#: DrQ's shift: 4 px of padding at 84 px.
DRQ_PAD, DRQ_SIZE = 4, 84
_PIXEL_KEYS = ("pixels", ("next", "pixels"))


@dataclass(frozen=True)
class PhotometricRanges:
    """Ranges of the photometric draws (a choice, docs/gvf.md): ``brightness`` (gain B,
    uniform), ``contrast`` (C, log-uniform), ``gamma`` (Gamma, log-uniform); each (low, high)
    with 0 < low <= high. The defaults span +-20% gain (the simulator's per-episode gain has a
    6% std, clipped at 0.6-1.4), +-20% contrast and gamma 0.8-1.25."""

    brightness: tuple[float, float] = (0.8, 1.2)
    contrast: tuple[float, float] = (0.8, 1.25)
    gamma: tuple[float, float] = (0.8, 1.25)

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "gamma"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi and math.isfinite(hi)):
                raise ValueError(f"PhotometricRanges.{name}: need 0 < low <= high, got {(lo, hi)}")


def shift_pad(height: int, width: int) -> tuple[int, int]:
    """DrQ's 4 px at 84 px scaled per axis: ``(round(4 H / 84), round(4 W / 84))`` px
    ((3, 6) for 60 x 120)."""
    return round(DRQ_PAD * height / DRQ_SIZE), round(DRQ_PAD * width / DRQ_SIZE)


def _check_images(images: torch.Tensor, name: str) -> None:
    if images.ndim != 4:
        raise ValueError(f"{name}: expected images of shape (B, C, H, W), got {tuple(images.shape)}")
    if images.dtype != torch.uint8 and not images.dtype.is_floating_point:
        raise TypeError(f"{name}: images must be uint8 or floating point, got {images.dtype}")


def _check_generator(generator: torch.Generator, device: torch.device, name: str) -> None:
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"{name}: generator must be a torch.Generator, got {type(generator).__name__}")
    if torch.device(generator.device).type != torch.device(device).type:
        raise ValueError(f"{name}: the generator is on {generator.device} but the batch on "
                         f"{device}: use torch.Generator(device=<the batch's device>)")


def shift_images(images: torch.Tensor, dy: torch.Tensor, dx: torch.Tensor,
                 max_dx: int | None = None) -> torch.Tensor:
    """Translates image b by (dy[b], dx[b]) px (down, right positive) with the border
    replicated: ``out[b, :, y, x] = images[b, :, clamp(y - dy), clamp(x - dx)]``.

    ``images`` (B, C, H, W) or (B, T, C, H, W) (the same shift for the T images of a row, e.g.
    s and s'); dy, dx: integer (B,); ``max_dx``: a bound on |dx| that the caller guarantees
    (px; None: computed, which synchronises a GPU). Returns a new tensor of the same dtype.

    Implementation: the rows are padded left and right by ``max_dx`` replicated columns, and
    every output row is one contiguous window of a padded source row (row ``clamp(y - dy)``,
    from column ``max_dx - dx``), copied by a single ``index_select`` over the windows: about
    3x cheaper on the CPU than a per-pixel ``gather``.
    """
    if images.ndim not in (4, 5):
        raise ValueError(f"shift_images: expected (B, C, H, W) or (B, T, C, H, W), got {tuple(images.shape)}")
    b, h, w = images.shape[0], images.shape[-2], images.shape[-1]
    if dy.shape != (b,) or dx.shape != (b,):
        raise ValueError(f"shift_images: dy, dx must have shape ({b},), got {tuple(dy.shape)}, {tuple(dx.shape)}")
    dev = images.device
    dy, dx = dy.to(dev).long(), dx.to(dev).long()
    pw = int(dx.abs().max()) if max_dx is None else int(max_dx)
    pw = min(pw, w - 1)
    dx = dx.clamp(-pw, pw)  # a shift of w - 1 or more leaves only the replicated edge
    flat = images.reshape(b, -1, h, w)  # (B, TC, H, W)
    tc = flat.shape[1]
    padded = torch.cat([flat[..., :1].expand(b, tc, h, pw), flat,
                        flat[..., -1:].expand(b, tc, h, pw)], -1).reshape(-1)
    wp = w + 2 * pw
    src = (torch.arange(h, device=dev)[None, :] - dy[:, None]).clamp_(0, h - 1)  # (B, H)
    plane = torch.arange(b, device=dev)[:, None, None] * tc + torch.arange(tc, device=dev)[None, :, None]
    start = (plane * h + src[:, None, :]) * wp + (pw - dx)[:, None, None]  # (B, TC, H)
    windows = padded.as_strided((padded.numel() - w + 1, w), (1, 1))
    return windows.index_select(0, start.reshape(-1)).reshape(images.shape)


def draw_shifts(batch: int, pad: tuple[int, int], generator: torch.Generator,
                device) -> tuple[torch.Tensor, torch.Tensor]:
    """Uniform integer shifts dy in [-pad_h, pad_h], dx in [-pad_w, pad_w] (B,) on ``device``."""
    ph, pw = pad
    if ph < 0 or pw < 0:
        raise ValueError(f"shift pad must be >= 0 px, got {pad}")
    dy = torch.randint(-ph, ph + 1, (batch,), generator=generator, device=device)
    dx = torch.randint(-pw, pw + 1, (batch,), generator=generator, device=device)
    return dy, dx


def random_shift(pixels: torch.Tensor, next_pixels: torch.Tensor | None,
                 generator: torch.Generator, pad: tuple[int, int] | None = None):
    """DrQ's random shift with one draw per row for s and s' (module docstring).

    Returns ``(pixels, next_pixels)`` (new tensors; ``next_pixels`` None if given None).
    ``pad``: (pad_h, pad_w) px, None = :func:`shift_pad` of the image size.
    """
    _check_images(pixels, "random_shift")
    _check_generator(generator, pixels.device, "random_shift")
    pad = shift_pad(*pixels.shape[-2:]) if pad is None else tuple(pad)
    dy, dx = draw_shifts(pixels.shape[0], pad, generator, pixels.device)
    if next_pixels is None:
        return shift_images(pixels, dy, dx, pad[1]), None
    if next_pixels.shape != pixels.shape:
        raise ValueError(f"random_shift: next pixels {tuple(next_pixels.shape)} != pixels {tuple(pixels.shape)}")
    both = shift_images(torch.stack([pixels, next_pixels], 1), dy, dx, pad[1])
    return both[:, 0], both[:, 1]


def photometric_images(images: torch.Tensor, brightness: torch.Tensor, contrast: torch.Tensor,
                       gamma: torch.Tensor) -> torch.Tensor:
    """``clip(B (0.5 + C (u^Gamma - 0.5)), 0, 1)`` per image, u = x / max (module docstring).

    images (B, C, H, W) or (B, T, C, H, W) uint8 (max 255, exact via a lookup table) or float
    (max 1); brightness, contrast, gamma (B,) > 0. Returns a new tensor of the same dtype.
    """
    b = images.shape[0]
    for name, v in (("brightness", brightness), ("contrast", contrast), ("gamma", gamma)):
        if v.shape != (b,):
            raise ValueError(f"photometric_images: {name} must have shape ({b},), got {tuple(v.shape)}")
    dev = images.device
    bb, cc, gg = (v.to(dev, torch.float32) for v in (brightness, contrast, gamma))

    def value_map(u: torch.Tensor) -> torch.Tensor:  # u (B, N) in [0, 1]
        return (bb[:, None] * (0.5 + cc[:, None] * (u.pow(gg[:, None]) - 0.5))).clamp_(0.0, 1.0)

    if images.dtype == torch.uint8:
        levels = torch.arange(256, device=dev, dtype=torch.float32).div_(255.0).expand(b, 256)
        lut = value_map(levels).mul_(255.0).round_().to(torch.uint8)  # (B, 256)
        return apply_luts(images.reshape(b, -1), lut).reshape(images.shape)
    if not images.dtype.is_floating_point:
        raise TypeError(f"photometric_images: images must be uint8 or floating point, got {images.dtype}")
    flat = images.reshape(b, -1).to(torch.float32).clamp(0.0, 1.0)
    return value_map(flat).to(images.dtype).reshape(images.shape)


def apply_luts(flat: torch.Tensor, lut: torch.Tensor, use_cv2: bool | None = None) -> torch.Tensor:
    """``out[b, i] = lut[b, flat[b, i]]`` for uint8 ``flat`` (B, N) and ``lut`` (B, 256).

    On the CPU one ``cv2.LUT`` per row (2-3x cheaper than torch's per-element indexing);
    elsewhere (``use_cv2=False`` forces it) one ``index_select`` of a flat table of the B
    tables at ``256 b + x`` (int32 indices, cheaper than ``gather``'s int64). Same result.
    """
    if use_cv2 is None:
        use_cv2 = flat.device.type == "cpu"
    if use_cv2:
        import cv2
        src, table = flat.contiguous().numpy(), lut.contiguous().numpy()
        out = torch.empty_like(flat)
        dst = out.numpy()
        for b in range(src.shape[0]):
            cv2.LUT(src[b], table[b], dst=dst[b])
        return out
    rows = torch.arange(flat.shape[0], device=flat.device, dtype=torch.int32).mul_(256)[:, None]
    index = flat.to(torch.int32).add_(rows).reshape(-1)
    return lut.reshape(-1).index_select(0, index).reshape(flat.shape)


def draw_photometric(batch: int, ranges: PhotometricRanges, generator: torch.Generator,
                     device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(brightness, contrast, gamma), each (B,) float32 on ``device`` (ranges as documented)."""
    u = torch.rand((3, batch), generator=generator, device=device)
    lo_b, hi_b = ranges.brightness
    brightness = lo_b + (hi_b - lo_b) * u[0]

    def log_uniform(v, lo, hi):
        return torch.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * v)

    return brightness, log_uniform(u[1], *ranges.contrast), log_uniform(u[2], *ranges.gamma)


def random_photometric(pixels: torch.Tensor, next_pixels: torch.Tensor | None,
                       generator: torch.Generator, ranges: PhotometricRanges = PhotometricRanges()):
    """Photometric jitter with one draw per row for s and s' (module docstring).

    Returns ``(pixels, next_pixels)`` (new tensors; ``next_pixels`` None if given None).
    """
    _check_images(pixels, "random_photometric")
    _check_generator(generator, pixels.device, "random_photometric")
    params = draw_photometric(pixels.shape[0], ranges, generator, pixels.device)
    if next_pixels is None:
        return photometric_images(pixels, *params), None
    if next_pixels.shape != pixels.shape or next_pixels.dtype != pixels.dtype:
        raise ValueError(f"random_photometric: next pixels {tuple(next_pixels.shape)} "
                         f"{next_pixels.dtype} != pixels {tuple(pixels.shape)} {pixels.dtype}")
    both = photometric_images(torch.stack([pixels, next_pixels], 1), *params)
    return both[:, 0], both[:, 1]


def split_augmentations(names: Sequence[str], field: str = "augment") -> tuple[bool, tuple[str, ...]]:
    """``(flip, batch_augmentations)`` of a config list, e.g. ``[flip, shift, photometric]`` ->
    ``(True, ("shift", "photometric"))``; an unknown or repeated name raises naming ``field``."""
    names = list(names)
    bad = [n for n in names if n not in AUGMENTATIONS]
    if bad:
        raise ValueError(f"{field}: unknown augmentation(s) {bad} (known: {list(AUGMENTATIONS)})")
    if len(set(names)) != len(names):
        raise ValueError(f"{field}: an augmentation is listed twice: {names}")
    return "flip" in names, tuple(n for n in BATCH_AUGMENTATIONS if n in names)


def augment_batch(batch: TensorDictBase, augmentations: Sequence[str], generator: torch.Generator,
                  *, pad: tuple[int, int] | None = None,
                  ranges: PhotometricRanges = PhotometricRanges()) -> TensorDictBase:
    """Applies ``augmentations`` (of :data:`BATCH_AUGMENTATIONS`, in the order shift then
    photometric) to ``batch["pixels"]`` and, when present, ``batch["next", "pixels"]``, with
    one draw per row shared by s and s'. Sets the new images into ``batch`` (other entries
    untouched) and returns it. The draws come from ``generator`` in a fixed order (shift's dy,
    dx, then photometric's three), so a seed reproduces the batch."""
    _, todo = split_augmentations(augmentations)
    if "flip" in augmentations:
        raise ValueError("augment_batch: 'flip' is the replay's (OfflineReplay(flip=True)), "
                         "not a batch augmentation; pass the others")
    pixels = batch.get("pixels", None)
    if pixels is None:
        raise KeyError("augment_batch: the batch has no 'pixels'")
    nxt = batch.get(("next", "pixels"), None)
    if "shift" in todo:
        pixels, nxt = random_shift(pixels, nxt, generator, pad)
    if "photometric" in todo:
        pixels, nxt = random_photometric(pixels, nxt, generator, ranges)
    batch.set("pixels", pixels)
    if nxt is not None:
        batch.set(("next", "pixels"), nxt)
    return batch
