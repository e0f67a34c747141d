"""Actor and critic networks of GVF-DDPG (Fig. 20) and of the DDPG baselines (Figs. 21-22).

Figs. 20-22 of the appendix are not printed (only their captions), so the layer sizes are a
**choice** (docs/ddpg.md):

* GVF-DDPG: actor psi -> FC 256 -> FC 256 -> 2 (tanh); critic [psi, a] -> FC 256 -> FC 256 -> 1.
  psi = [phi, last_steer, last_speed_cmd, speed / max_speed] (``n_phi + 3`` values).
* DDPG-Image / DDPG-LowDim: each network has its *own* Fig. 10 feature extractor
  (:class:`gvfrl.modules.networks.ImageStateEncoder`: conv(pixels) + [speed, last_action]),
  the LowDim variant appends [alpha, beta] to the features; then the same FC stacks.

Every network sees the speed normalized as ``speed_kmh / max_speed_kmh`` (so in [0, ~1]) and
the last action in [-1, 1] (the appendix: "steering and target speed input ... normalized to
[-1, 1]"; the action box already is). The actor's output layer is initialised U(-1e-3, 1e-3)
with zero bias and squashed by tanh into [-1, 1] [paper].

The GVF predictor and the behavior discriminator are gvfrl.modules' networks wrapped by
:class:`SpeedScaled`, which normalizes the km/h speed before their encoders (they are
written for the Jackal's m/s speeds, already O(1)).
"""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl.modules import ValueOperator

from ..modules.networks import (
    LIGHT_CHANNELS,
    PAPER_CHANNELS,
    BehaviorNetwork,
    GVFNetwork,
    ImageStateEncoder,
    mlp,
)

from ..objectives.precision import autocast, check_autocast_dtype

__all__ = [
    "SpeedScaled",
    "PsiActor",
    "PsiCritic",
    "ImageActor",
    "ImageCritic",
    "make_gvf_modules",
    "make_actor_critic",
    "psi_from_phi",
    "init_actor_output",
]

STATE_KEYS = ["pixels", "speed", "last_action"]


def init_actor_output(layer: nn.Linear, bound: float = 1e-3) -> None:
    """The appendix's actor output init: weight U(-bound, bound), bias 0."""
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.zeros_(layer.bias)


def psi_from_phi(phi: torch.Tensor, last_action: torch.Tensor, speed: torch.Tensor, speed_scale: float) -> torch.Tensor:
    """psi = [phi, last_steer, last_speed_cmd, speed * speed_scale], shape (*B, n_phi + 3)."""
    return torch.cat([phi, last_action[..., :2].to(phi.dtype), speed.to(phi.dtype) * speed_scale], dim=-1)


class SpeedScaled(nn.Module):
    """Calls ``net(pixels, speed * scale, *rest)``: km/h -> [0, ~1] before an encoder.

    Args:
        net: a gvfrl.modules network taking ``(pixels, speed, last_action, ...)``.
        scale: factor applied to the speed (1 / max_speed_kmh).
    """

    def __init__(self, net: nn.Module, scale: float) -> None:
        super().__init__()
        self.net = net
        self.scale = float(scale)

    def forward(self, pixels, speed, *rest):
        """Forwards with the scaled speed."""
        return self.net(pixels, speed * self.scale, *rest)


class PsiActor(nn.Module):
    """GVF-DDPG actor pi(psi) (Fig. 20a, sizes a choice): MLP -> tanh, in [-1, 1]^2.

    Args:
        n_psi: length of psi (n_phi + 3).
        hidden: hidden sizes (default 256-256).
        action_dim: 2 (steer, speed command).
    """

    def __init__(self, n_psi: int, hidden: Sequence[int] = (256, 256), action_dim: int = 2) -> None:
        super().__init__()
        self.net = mlp([n_psi, *hidden, action_dim])
        init_actor_output(self.net[-1])

    def forward(self, psi: torch.Tensor) -> torch.Tensor:
        """Action (*B, 2) in [-1, 1]."""
        return torch.tanh(self.net(psi))


class PsiCritic(nn.Module):
    """GVF-DDPG critic Q(psi, a) (Fig. 20b, sizes a choice): [psi, a] -> MLP -> 1."""

    def __init__(self, n_psi: int, hidden: Sequence[int] = (256, 256), action_dim: int = 2) -> None:
        super().__init__()
        self.net = mlp([n_psi + action_dim, *hidden, 1])

    def forward(self, psi: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q-value (*B, 1)."""
        return self.net(torch.cat([psi, action], dim=-1))


def _encoder(height: int, width: int, light: bool, channels_last: bool, n_lowdim: int) -> ImageStateEncoder:
    return ImageStateEncoder(height, width, channels=LIGHT_CHANNELS if light else PAPER_CHANNELS,
                             n_lowdim=n_lowdim, channels_last=channels_last)


class _ImageFeatures(nn.Module):
    """Fig. 10 features of [pixels, speed * scale, last_action (, lowdim)].

    ``autocast_dtype`` (e.g. ``torch.bfloat16``) runs the convolutions under
    ``torch.autocast``; the features are cast back to float32 for the heads and the loss.
    """

    def __init__(self, height, width, light, channels_last, speed_scale, n_extra, autocast_dtype=None):
        super().__init__()
        check_autocast_dtype(type(self).__name__, autocast_dtype)
        self.encoder = _encoder(height, width, light, channels_last, 3 + n_extra)
        self.speed_scale = float(speed_scale)
        self.n_extra = n_extra
        self.autocast_dtype = autocast_dtype

    def features(self, pixels, speed, last_action, extra=None):
        lowdim = [speed * self.speed_scale, last_action]
        if self.n_extra:
            lowdim.append(extra)
        low = torch.cat(lowdim, dim=-1).to(torch.float32)
        with autocast(self.autocast_dtype, pixels.device):
            image = self.encoder.image_features(pixels)
        return torch.cat([image.to(torch.float32), low], dim=-1)


class ImageActor(_ImageFeatures):
    """DDPG-Image / DDPG-LowDim actor (Fig. 22): Fig. 10 features -> MLP -> tanh.

    Args:
        height, width: image size (64 x 128).
        hidden: FC sizes (choice 256-256).
        light, channels_last: encoder options.
        speed_scale: 1 / max_speed_kmh.
        n_extra: extra observation values appended to the features (2 for LowDim's
            [alpha, beta], 0 for DDPG-Image).
        autocast_dtype: run the convolutions under ``torch.autocast`` (None: float32).
    """

    def __init__(self, height: int, width: int, hidden: Sequence[int] = (256, 256), *, light: bool = False,
                 channels_last: bool = True, speed_scale: float = 0.01, n_extra: int = 0, action_dim: int = 2,
                 autocast_dtype: torch.dtype | None = None) -> None:
        super().__init__(height, width, light, channels_last, speed_scale, n_extra, autocast_dtype)
        self.net = mlp([self.encoder.out_features, *hidden, action_dim])
        init_actor_output(self.net[-1])

    def forward(self, pixels, speed, last_action, *extra):
        """Action (*B, 2) in [-1, 1]."""
        return torch.tanh(self.net(self.features(pixels, speed, last_action, *extra)))


class ImageCritic(_ImageFeatures):
    """DDPG-Image / DDPG-LowDim critic (Fig. 21): [features, a] -> MLP -> Q."""

    def __init__(self, height: int, width: int, hidden: Sequence[int] = (256, 256), *, light: bool = False,
                 channels_last: bool = True, speed_scale: float = 0.01, n_extra: int = 0, action_dim: int = 2,
                 autocast_dtype: torch.dtype | None = None) -> None:
        super().__init__(height, width, light, channels_last, speed_scale, n_extra, autocast_dtype)
        self.net = mlp([self.encoder.out_features + action_dim, *hidden, 1])

    def forward(self, pixels, speed, last_action, *rest):
        """Q-value (*B, 1); ``rest`` is ``(lowdim, action)`` or ``(action,)``."""
        *extra, action = rest
        return self.net(torch.cat([self.features(pixels, speed, last_action, *extra), action], dim=-1))


def make_gvf_modules(height: int, width: int, n_phi: int, *, speed_scale: float, light: bool = False,
                     channels_last: bool = True,
                     action_dims: Sequence[int] | None = None) -> tuple[TensorDictModule, TensorDictModule]:
    """The GVF predictor (writes ``phi``) and the behavior discriminator (``behavior_logit``).

    Built from :class:`gvfrl.modules.networks.GVFNetwork` / ``BehaviorNetwork`` (FC 512-384
    head of Fig. 11a, Fig. 11b), each with its own encoder, speed normalized by ``speed_scale``;
    the discriminator reads the action dimensions ``action_dims`` (None: all; ``algo.tau_dims``).
    """
    enc = lambda: _encoder(height, width, light, channels_last, 3)  # noqa: E731
    predictor = TensorDictModule(SpeedScaled(GVFNetwork(enc(), n_phi), speed_scale), in_keys=list(STATE_KEYS),
                                 out_keys=["phi"])
    discriminator = TensorDictModule(SpeedScaled(BehaviorNetwork(enc(), 2, action_dims=action_dims), speed_scale),
                                     in_keys=[*STATE_KEYS, "action"], out_keys=["behavior_logit"])
    return predictor, discriminator


def make_actor_critic(agent: str, *, n_psi: int = 0, height: int = 64, width: int = 128,
                      hidden: Sequence[int] = (256, 256), light: bool = False, channels_last: bool = True,
                      speed_scale: float = 0.01, autocast_dtype: torch.dtype | None = None
                      ) -> tuple[TensorDictModule, ValueOperator]:
    """Actor (writes ``action``) and critic (writes ``state_action_value``) of an agent.

    Args:
        agent: "gvf_ddpg" (inputs ``psi``), "ddpg_image" (pixels, speed, last_action) or
            "ddpg_lowdim" (also ``lowdim``).
        n_psi: length of psi (GVF-DDPG only).
        autocast_dtype: image agents' convolutions under ``torch.autocast`` (None: float32).
    """
    hidden = [int(h) for h in hidden]
    if agent == "gvf_ddpg":
        if n_psi < 4:
            raise ValueError(f"make_actor_critic: n_psi must be n_phi + 3 >= 4, got {n_psi}")
        actor = TensorDictModule(PsiActor(n_psi, hidden), in_keys=["psi"], out_keys=["action"])
        critic = ValueOperator(PsiCritic(n_psi, hidden), in_keys=["psi", "action"])
        return actor, critic
    if agent not in ("ddpg_image", "ddpg_lowdim"):
        raise ValueError(f"make_actor_critic: unknown agent {agent!r}")
    n_extra = 2 if agent == "ddpg_lowdim" else 0
    keys = [*STATE_KEYS] + (["lowdim"] if n_extra else [])
    kw = dict(light=light, channels_last=channels_last, speed_scale=speed_scale, n_extra=n_extra,
              autocast_dtype=autocast_dtype)
    actor = TensorDictModule(ImageActor(height, width, hidden, **kw), in_keys=keys, out_keys=["action"])
    critic = ValueOperator(ImageCritic(height, width, hidden, **kw), in_keys=[*keys, "action"])
    return actor, critic
