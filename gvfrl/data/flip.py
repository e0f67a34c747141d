"""Flip augmentation: mirror the world about the vehicle's longitudinal axis.

docs/conventions.md: mirroring negates alpha, beta, the steering action and the last
steering action, and mirrors the image left-right. Speeds (and the target-speed action) are
unchanged. The paper creates flipped copies of the data "to improve generalization ... and
balance the left-right biases" (appendix, data processing).

The flip is applied at read time (``gvfrl.data.replay``), never stored. It works on the
dataset layout (``alpha``, ``beta``) as well as on transitions (``cumulant`` = [alpha, beta],
``lowdim`` = [alpha, beta], nested ``("next", ...)`` entries).
"""

from __future__ import annotations

from typing import MutableMapping

import torch
from tensordict import TensorDictBase

__all__ = ["NEGATED_KEYS", "STEER_KEYS", "MIRRORED_KEYS", "flip_", "flip_tensors_"]

#: keys whose every component changes sign under the mirror.
NEGATED_KEYS: tuple[str, ...] = ("alpha", "beta", "beta_ahead", "cumulant", "lowdim")
#: keys whose first component (steering) changes sign.
STEER_KEYS: tuple[str, ...] = ("action", "last_action")
#: image keys mirrored left-right (last dimension = image width).
MIRRORED_KEYS: tuple[str, ...] = ("pixels",)


def _flip_one(key: str, value: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if key in MIRRORED_KEYS:
        if mask is None:
            return value.flip(-1)
        out = value.clone()
        out[mask] = value[mask].flip(-1)
        return out
    if key in NEGATED_KEYS:
        flipped = -value
    else:
        flipped = value.clone()
        flipped[..., 0] = -value[..., 0]
    if mask is None:
        return flipped
    m = mask.reshape(mask.shape + (1,) * (value.ndim - mask.ndim))
    return torch.where(m, flipped, value)


def flip_tensors_(
    tensors: MutableMapping[str, torch.Tensor], mask: torch.Tensor | None = None, *, skip: tuple[str, ...] = ()
) -> MutableMapping:
    """Flips the known keys of a flat ``{key: tensor}`` mapping in place (new tensors).

    Args:
        tensors: mapping of key to tensor with a leading batch dimension.
        mask: bool (B,) selecting the rows to flip; ``None`` flips every row.
        skip: keys to leave alone (e.g. pixels already mirrored by the caller).
    Unknown keys are left untouched.
    """
    for key in list(tensors):
        if key in skip:
            continue
        if key in NEGATED_KEYS or key in STEER_KEYS or key in MIRRORED_KEYS:
            tensors[key] = _flip_one(key, tensors[key], mask)
    return tensors


def flip_(tensordict: TensorDictBase, mask: torch.Tensor | None = None) -> TensorDictBase:
    """Flips a TensorDict in place, including its ``"next"`` sub-tensordict.

    Args:
        tensordict: transitions or dataset rows (batch dimension first).
        mask: bool tensor of shape ``tensordict.shape[:1]``; ``None`` flips every row.
    """
    if mask is not None and mask.shape != tensordict.shape[:1]:
        raise ValueError(f"flip_: mask has shape {tuple(mask.shape)}, expected {tuple(tensordict.shape[:1])}")
    for key in list(tensordict.keys()):
        value = tensordict.get(key)
        if isinstance(value, TensorDictBase):
            if key == "next":
                flip_(value, mask)
            continue
        if key in NEGATED_KEYS or key in STEER_KEYS or key in MIRRORED_KEYS:
            tensordict.set(key, _flip_one(key, value, mask))
    return tensordict
