"""Networks of the GVF learner: feature extractor (Fig. 10), GVF head (Fig. 11a), behavior
discriminator (Fig. 11b) and the predictive representation psi.

Fig. 10 of the paper (the image feature extractor) is not available to us; only its caption
is ("concatenates features from the image with low-dimensional state information from the
robot like speed and last action"). Our **choice** (docs/gvf.md): four 2-D convolutions
with stride 2 and ReLU over the gray image scaled to [0, 1], flattened, concatenated with
``speed`` and ``last_action``.

* paper-sized: channels (32, 64, 64, 128), kernels (5, 3, 3, 3);
* light: channels (8, 16, 16, 32), same kernels.

The GVF head is FC 512 -> 384 -> n_phi (ReLU hidden, linear output) as in Fig. 11a; the
discriminator concatenates the features with the action and applies FC 512 -> 256 -> 1
(a logit; the hidden sizes are a choice).

Inputs follow docs/conventions.md: ``pixels`` uint8 (*B, 1, H, W), ``speed`` float32
(*B, 1), ``last_action`` and ``action`` float32 (*B, 2). Any number of leading batch
dimensions is accepted.

``channels_last=True`` stores the convolution weights and activations in NHWC order, which
oneDNN's CPU convolutions prefer (bench/bench_gvf.py measures it).
"""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn

__all__ = [
    "mlp",
    "mlp_no_grad",
    "PAPER_CHANNELS",
    "LIGHT_CHANNELS",
    "ImageStateEncoder",
    "GVFNetwork",
    "BehaviorNetwork",
    "make_gvf_predictor",
    "make_behavior_discriminator",
    "PredictiveRepresentation",
    "LOWDIM_STATE_KEY",
    "LOWDIM_STATE_DIM",
    "make_lowdim_state",
]

PAPER_CHANNELS: tuple[int, ...] = (32, 64, 64, 128)
LIGHT_CHANNELS: tuple[int, ...] = (8, 16, 16, 32)
DEFAULT_KERNELS: tuple[int, ...] = (5, 3, 3, 3)
STATE_KEYS: tuple[str, ...] = ("pixels", "speed", "last_action")


def _conv_out(size: int, kernel: int, stride: int) -> int:
    padding = kernel // 2
    return (size + 2 * padding - kernel) // stride + 1


def _fused_linear_relu_available() -> bool:
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise")


def _mkldnn_bf16_native() -> bool:
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


_FUSED_LINEAR_RELU = _fused_linear_relu_available()
_FUSED_BF16 = _FUSED_LINEAR_RELU and _mkldnn_bf16_native()


def mlp_no_grad(layers: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``layers(x)`` for inference (no autograd graph), with each ``Linear -> ReLU`` pair run
    as one oneDNN matmul with a ReLU post-op on CPU.

    The same computation as ``layers(x)`` (bias add and ReLU happen on the matmul's output in
    the kernel instead of in two more passes over it; results agree to float rounding, as
    the kernels may sum in another order); under CPU bfloat16 autocast the inputs, weights and
    bias are cast to bfloat16 first, as autocast does for ``nn.Linear``. ``layers`` may hold
    ``nn.Linear``, ``nn.ReLU`` and any other module (run as is). Without oneDNN (or with
    ``torch.backends.mkldnn.enabled`` off), on other devices, with gradients enabled, under
    float16 autocast, or under bfloat16 autocast on a CPU without native bfloat16 support, it
    is ``layers(x)``; so is it under ``torch.compile`` (which fuses the pair itself).
    """
    if (torch.is_grad_enabled() or x.device.type != "cpu" or not _FUSED_LINEAR_RELU
            or not torch.backends.mkldnn.enabled or torch.compiler.is_compiling()):
        return layers(x)
    dtype = torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else None
    if dtype is not None and (dtype != torch.bfloat16 or not _FUSED_BF16):
        return layers(x)  # float16 autocast, or bfloat16 without native support: nn.Linear's kernels
    mods = list(layers)
    i = 0
    while i < len(mods):
        m = mods[i]
        nxt = mods[i + 1] if i + 1 < len(mods) else None
        if isinstance(m, nn.Linear) and isinstance(nxt, nn.ReLU):
            w, b = m.weight, m.bias
            if dtype is not None:
                x, w = x.to(dtype), w.to(dtype)
                b = b.to(dtype) if b is not None else None
            if x.dtype in (torch.float32, torch.bfloat16) and w.dtype == x.dtype:
                x = torch.ops.mkldnn._linear_pointwise(x.contiguous(), w, b, "relu", [], "")
                i += 2
                continue
        x = m(x)
        i += 1
    return x


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers of ``sizes`` with ReLU between them (linear output)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class ImageStateEncoder(nn.Module):
    """Fig. 10 feature extractor (our reconstruction): conv stack + [speed, last_action].

    Args:
        height, width: image size in pixels (Jackal 60x120, TORCS-like 64x128).
        channels: output channels of the stride-2 convolutions (paper-sized
            :data:`PAPER_CHANNELS` or :data:`LIGHT_CHANNELS`).
        kernels: kernel size of each convolution (padding ``k // 2``).
        in_channels: image channels (1: gray).
        n_lowdim: length of the low-dimensional state appended (speed 1 + last_action 2).
        channels_last: run the convolutions in NHWC memory format.

    Attributes:
        out_features: length of the feature vector.
    """

    def __init__(
        self,
        height: int,
        width: int,
        channels: Sequence[int] = PAPER_CHANNELS,
        kernels: Sequence[int] = DEFAULT_KERNELS,
        in_channels: int = 1,
        n_lowdim: int = 3,
        channels_last: bool = True,
    ) -> None:
        super().__init__()
        if height < 1 or width < 1:
            raise ValueError(f"ImageStateEncoder: image size must be positive, got {height}x{width}")
        if len(channels) != len(kernels) or not channels:
            raise ValueError(
                f"ImageStateEncoder: channels {tuple(channels)} and kernels {tuple(kernels)} "
                "must be non-empty and of equal length"
            )
        self.height, self.width, self.in_channels = int(height), int(width), int(in_channels)
        layers: list[nn.Module] = []
        c_in, h, w = in_channels, height, width
        for c_out, k in zip(channels, kernels):
            layers += [nn.Conv2d(c_in, c_out, k, stride=2, padding=k // 2), nn.ReLU(inplace=True)]
            c_in, h, w = c_out, _conv_out(h, k, 2), _conv_out(w, k, 2)
        self.conv = nn.Sequential(*layers)
        self.conv_out_shape = (c_in, h, w)
        self.n_lowdim = n_lowdim
        self.out_features = c_in * h * w + n_lowdim
        self.channels_last = channels_last
        if channels_last:
            self.conv.to(memory_format=torch.channels_last)

    def _check_pixels(self, pixels: torch.Tensor) -> None:
        expected = (self.in_channels, self.height, self.width)
        if pixels.ndim < 4 or tuple(pixels.shape[-3:]) != expected:
            raise ValueError(
                f"ImageStateEncoder: 'pixels' must have shape (*B, {expected[0]}, {expected[1]}, "
                f"{expected[2]}), got {tuple(pixels.shape)}"
            )

    def image_features(self, pixels: torch.Tensor) -> torch.Tensor:
        """Flattened conv features of ``pixels`` (uint8 in [0, 255] or float in [0, 1])."""
        self._check_pixels(pixels)
        batch = pixels.shape[:-3]
        x = pixels.reshape(-1, *pixels.shape[-3:])
        if x.dtype == torch.uint8:
            x = x.to(torch.float32).mul_(1.0 / 255.0)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        x = self.conv(x).flatten(1)
        return x.reshape(*batch, x.shape[-1])

    def forward(self, pixels: torch.Tensor, speed: torch.Tensor, last_action: torch.Tensor) -> torch.Tensor:
        """Features ``[conv(pixels), speed, last_action]`` of shape (*B, out_features)."""
        lowdim = torch.cat([speed, last_action], dim=-1)
        if lowdim.shape[-1] != self.n_lowdim:
            raise ValueError(
                f"ImageStateEncoder: speed {tuple(speed.shape)} and last_action "
                f"{tuple(last_action.shape)} must concatenate to {self.n_lowdim} values"
            )
        return torch.cat([self.image_features(pixels), lowdim.to(torch.float32)], dim=-1)


class GVFNetwork(nn.Module):
    """Prediction model (Fig. 11a): encoder -> FC 512 -> FC 384 -> n_phi predictions phi.

    Args:
        encoder: an :class:`ImageStateEncoder`.
        n_phi: number of predictions (n_cumulants * n_gammas, cumulant-major).
        hidden: hidden layer sizes (paper: (512, 384)).
    """

    def __init__(self, encoder: ImageStateEncoder, n_phi: int, hidden: Sequence[int] = (512, 384)) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = mlp([encoder.out_features, *hidden, n_phi])

    def forward(self, pixels: torch.Tensor, speed: torch.Tensor, last_action: torch.Tensor) -> torch.Tensor:
        """Predictions phi of shape (*B, n_phi)."""
        return self.head(self.encoder(pixels, speed, last_action))


class BehaviorNetwork(nn.Module):
    """Behavior discriminator g(a, s) (Fig. 11b): [encoder(s), a] -> FC -> one logit.

    ``sigmoid(logit)`` estimates mu / (mu + eta) at the optimum of the BCE objective.

    Args:
        encoder: an :class:`ImageStateEncoder` (its own, not shared with the predictor).
        action_dim: action length (2).
        hidden: hidden layer sizes (choice: (512, 256)).
        action_dims: the action dimensions the head reads (None: all). With ``[0]`` g
            estimates the behavior's marginal over steering, for a target policy that sets the
            steering only (``algo.gvf.tau_dims``, :mod:`gvfrl.gvf.policies`).
    """

    def __init__(self, encoder: ImageStateEncoder, action_dim: int = 2, hidden: Sequence[int] = (512, 256),
                 action_dims: Sequence[int] | None = None) -> None:
        super().__init__()
        from ..gvf.policies import check_dims
        self.encoder = encoder
        self.action_dim = action_dim
        self.action_dims = check_dims(action_dims, action_dim, "BehaviorNetwork")
        read = action_dim if self.action_dims is None else len(self.action_dims)
        self.head = mlp([encoder.out_features + read, *hidden, 1])

    def forward(
        self, pixels: torch.Tensor, speed: torch.Tensor, last_action: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """Logit of shape (*B, 1)."""
        if action.shape[-1] != self.action_dim:
            raise ValueError(
                f"BehaviorNetwork: 'action' must have {self.action_dim} values, got {tuple(action.shape)}"
            )
        features = self.encoder(pixels, speed, last_action)
        if self.action_dims is not None:
            action = action[..., self.action_dims]
        return self.head(torch.cat([features, action.to(features.dtype)], dim=-1))


def _encoder(height: int, width: int, light: bool, channels_last: bool, in_channels: int = 1) -> ImageStateEncoder:
    return ImageStateEncoder(
        height, width, channels=LIGHT_CHANNELS if light else PAPER_CHANNELS, in_channels=in_channels,
        channels_last=channels_last
    )


def make_gvf_predictor(
    height: int,
    width: int,
    n_phi: int,
    *,
    light: bool = False,
    channels_last: bool = True,
    out_key: str = "phi",
    in_channels: int = 1,
) -> TensorDictModule:
    """The GVF predictor as a TensorDictModule reading pixels/speed/last_action, writing phi.

    Args:
        height, width: image size.
        n_phi: number of predictions (n_cumulants * n_gammas).
        light: use :data:`LIGHT_CHANNELS` instead of :data:`PAPER_CHANNELS`.
        channels_last: NHWC convolutions.
        out_key: output key (default ``"phi"``).
        in_channels: image channels (1; ``len(frame_lags)`` stacked frames, :mod:`gvfrl.data.frames`).
    """
    net = GVFNetwork(_encoder(height, width, light, channels_last, in_channels), n_phi)
    return TensorDictModule(net, in_keys=list(STATE_KEYS), out_keys=[out_key])


def make_behavior_discriminator(
    height: int,
    width: int,
    *,
    action_dim: int = 2,
    light: bool = False,
    channels_last: bool = True,
    out_key: str = "behavior_logit",
    action_dims: Sequence[int] | None = None,
    in_channels: int = 1,
) -> TensorDictModule:
    """The behavior discriminator as a TensorDictModule writing one logit (*B, 1); it reads the
    action dimensions ``action_dims`` (None: all) and images of ``in_channels`` stacked frames."""
    net = BehaviorNetwork(_encoder(height, width, light, channels_last, in_channels), action_dim,
                          action_dims=action_dims)
    return TensorDictModule(net, in_keys=[*STATE_KEYS, "action"], out_keys=[out_key])


class PredictiveRepresentation(TensorDictModuleBase):
    """psi = [phi, last_steer, last_speed, speed]: the state of the GVF-BCQ / GVF-DDPG agents.

    Runs the (trained) GVF predictor and appends the low-dimensional state, giving a vector
    of length n_phi + 3 under ``psi`` (docs/conventions.md).

    Args:
        predictor: a TensorDictModule writing ``phi_key``.
        frozen: compute phi without gradients (the agents do not train the GVFs).
        phi_key, last_action_key, speed_key, out_key: tensordict keys.
    """

    def __init__(
        self,
        predictor: TensorDictModule,
        *,
        frozen: bool = True,
        phi_key="phi",
        last_action_key="last_action",
        speed_key="speed",
        out_key="psi",
    ) -> None:
        super().__init__()
        self.predictor = predictor
        self.frozen = frozen
        self.phi_key, self.last_action_key, self.speed_key = phi_key, last_action_key, speed_key
        self.in_keys = list(dict.fromkeys([*predictor.in_keys, last_action_key, speed_key]))
        self.out_keys = [phi_key, out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``phi`` and ``psi`` into ``tensordict`` and returns it."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            self.predictor(tensordict)
        phi = tensordict.get(self.phi_key)
        last = tensordict.get(self.last_action_key)
        speed = tensordict.get(self.speed_key)
        if speed.shape[-1:] != (1,):
            raise ValueError(f"PredictiveRepresentation: '{self.speed_key}' must end in size 1, got {tuple(speed.shape)}")
        psi = torch.cat([phi, last[..., :2].to(phi.dtype), speed.to(phi.dtype)], dim=-1)
        tensordict.set(self.out_keys[1], psi)
        return tensordict


#: the oracle's state key and width: [alpha, beta, last_steer, last_speed, speed]
LOWDIM_STATE_KEY = "lowdim_state"
LOWDIM_STATE_DIM = 5


def make_lowdim_state(lowdim_key: str = "lowdim", out_key: str = LOWDIM_STATE_KEY) -> PredictiveRepresentation:
    """The oracle's state (``algo=lowdim_bcq``): psi's layout with the true [alpha, beta]
    (``lowdim``, docs/conventions.md) in place of the predictions: ``[alpha, beta, last_steer,
    last_speed, speed]`` under ``out_key``. The same module builds it from the dataset's labels
    in training and from the simulator's (or a localization's) values in closed loop."""
    passthrough = TensorDictModule(nn.Identity(), in_keys=[lowdim_key], out_keys=[lowdim_key])
    return PredictiveRepresentation(passthrough, frozen=True, phi_key=lowdim_key, out_key=out_key)
