"""Networks of continuous BCQ (Fujimoto, Meger, Precup, ICML 2019) for gvfrl.

Three plain ``nn.Module`` s, all fed a state vector (``psi`` for GVF-BCQ, the shared image
feature vector for E2E-BCQ) and working on actions inside a box ``[low, high]`` (Jackal:
steering in rad ``[-pi/2, pi/2]``, target speed in m/s ``[0.1, 0.6]``):

- :class:`BCQVAE`: the conditional VAE (generative model of the behavior policy),
- :class:`BCQPerturbation`: the perturbation actor xi(s, a),
- :class:`BCQTwinCritic`: the twin critics as one module (one MLP per critic).

Latents are drawn with ``torch.randn`` inside the modules on purpose: TorchRL runs loss
``forward`` and ``*_loss`` methods under deterministic exploration mode, where a probabilistic
module would return its mode instead of a sample.

The paper appendix (Figs. 12, 13) gives fully connected networks, hidden 256, ReLU, latent
dimension 4, actions clipped to the box. Choices where the paper is silent (constructor
arguments): two hidden layers per network (as the reference code), the tanh-affine map of the
decoder output into the box, the perturbation bound ``phi * (high - low) / 2`` (the reference's
``phi * max_action`` for a symmetric box), latent clip 0.5 when sampling without the encoder.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import math

import torch
from torch import nn

from ..modules.networks import mlp_no_grad

__all__ = [
    "ActionBox",
    "BCQVAE",
    "BCQPerturbation",
    "BCQTwinCritic",
    "BCQNetworks",
    "make_bcq_networks",
    "JACKAL_ACTION_LOW",
    "JACKAL_ACTION_HIGH",
]

#: Jackal action box of the paper appendix: [steer (rad), target speed (m/s)].
JACKAL_ACTION_LOW = (-math.pi / 2, 0.1)
JACKAL_ACTION_HIGH = (math.pi / 2, 0.6)


def _as_bound(value, name: str) -> torch.Tensor:
    out = torch.as_tensor(value, dtype=torch.float32).flatten().clone()
    if out.numel() == 0 or not torch.isfinite(out).all():
        raise ValueError(f"bcq_networks: {name} must be a non-empty finite vector, got {value!r}")
    return out


class ActionBox(nn.Module):
    """The action box ``[low, high]`` as buffers, with the squash / clamp maps BCQ uses.

    Args:
        low, high: per-dimension bounds (sequence or tensor of shape ``(action_dim,)``), in the
            action's units (Jackal: rad, m/s).
    """

    def __init__(self, low, high) -> None:
        super().__init__()
        low = _as_bound(low, "action_low")
        high = _as_bound(high, "action_high")
        if low.shape != high.shape:
            raise ValueError(
                f"bcq_networks: action_low {tuple(low.shape)} and action_high {tuple(high.shape)} differ in shape"
            )
        if not (high > low).all():
            raise ValueError(f"bcq_networks: need action_high > action_low, got low={low.tolist()} high={high.tolist()}")
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.register_buffer("half_range", (high - low) / 2)
        self.register_buffer("centre", (high + low) / 2)

    @property
    def action_dim(self) -> int:
        return self.low.numel()

    def squash(self, x: torch.Tensor) -> torch.Tensor:
        """Map an unbounded pre-activation into the box: ``centre + half_range * tanh(x)``."""
        return torch.addcmul(self.centre, self.half_range, torch.tanh(x))

    def clamp(self, action: torch.Tensor) -> torch.Tensor:
        """Clamp an action into the box."""
        return torch.clamp(action, self.low, self.high)


def _mlp(in_dim: int, out_dim: int, hidden: int, depth: int = 2) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = in_dim
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


#: below this state width, repeating the state is cheaper than the split first layer's extra add
SPLIT_FIRST_LAYER_MIN_STATE = 32


def _mlp_repeated(mlp: nn.Sequential, state: torch.Tensor, other: torch.Tensor, n: int) -> torch.Tensor:
    """``mlp(cat([state.repeat_interleave(n, 0), other], -1))`` without repeating a wide state.

    For states of at least :data:`SPLIT_FIRST_LAYER_MIN_STATE` features the first layer is split
    as ``W_s s + W_x x + b``: ``W_s s`` is computed once per state and broadcast over its ``n``
    rows of ``other`` (rows grouped per state, as ``repeat_interleave``). For E2E-BCQ, where the
    state is a wide image feature vector, this removes most of the target's work.
    """
    s_dim = state.shape[-1]
    if s_dim < SPLIT_FIRST_LAYER_MIN_STATE:
        return mlp_no_grad(mlp, torch.cat([state.repeat_interleave(n, 0), other], -1))
    first: nn.Linear = mlp[0]
    h_state = nn.functional.linear(state, first.weight[:, :s_dim])  # (B, H)
    h = nn.functional.linear(other, first.weight[:, s_dim:], first.bias)  # (B * n, H)
    h.view(state.shape[0], n, -1).add_(h_state.unsqueeze(1))
    return mlp_no_grad(mlp[1:], h)


class BCQVAE(nn.Module):
    """Conditional VAE of the behavior policy: encoder (s, a) -> (mean, log-std), decoder (s, z) -> a.

    Args:
        state_dim: size of the state vector (11 for psi on the Jackal).
        action_low, action_high: the action box.
        latent_dim: latent size (paper appendix: 4; reference code: 2 * action_dim).
        hidden: hidden width (paper: 256).
        log_std_bounds: clamp of the encoder's log-std (reference: (-4, 15)).
        latent_clip: |z| bound when sampling the prior without the encoder (reference: 0.5).
    """

    def __init__(
        self,
        state_dim: int,
        action_low,
        action_high,
        *,
        latent_dim: int = 4,
        hidden: int = 256,
        log_std_bounds: tuple[float, float] = (-4.0, 15.0),
        latent_clip: float = 0.5,
    ) -> None:
        super().__init__()
        self.box = ActionBox(action_low, action_high)
        a = self.box.action_dim
        if state_dim <= 0 or latent_dim <= 0 or hidden <= 0:
            raise ValueError(
                f"BCQVAE: state_dim, latent_dim, hidden must be positive, got {state_dim}, {latent_dim}, {hidden}"
            )
        if latent_clip <= 0:
            raise ValueError(f"BCQVAE: latent_clip must be > 0, got {latent_clip}")
        self.state_dim, self.action_dim, self.latent_dim = state_dim, a, latent_dim
        self.log_std_bounds = (float(log_std_bounds[0]), float(log_std_bounds[1]))
        self.latent_clip = float(latent_clip)
        self.encoder = _mlp(state_dim + a, 2 * latent_dim, hidden)
        self.decoder = _mlp(state_dim + latent_dim, a, hidden)

    def encode(self, state: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior parameters ``(mean, log_std)``, log-std clamped to ``log_std_bounds``."""
        mean, log_std = self.encoder(torch.cat([state, action], -1)).chunk(2, -1)
        return mean, log_std.clamp(*self.log_std_bounds)

    def sample_prior(self, batch_shape: Sequence[int], device=None, dtype=None) -> torch.Tensor:
        """z ~ N(0, 1) clipped to ``[-latent_clip, latent_clip]``, shape ``(*batch_shape, latent_dim)``."""
        z = torch.randn(*batch_shape, self.latent_dim, device=device, dtype=dtype)
        return z.clamp_(-self.latent_clip, self.latent_clip)

    def decode(self, state: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """Decode an action in the box; without ``z`` the clipped prior is sampled."""
        if z is None:
            z = self.sample_prior(state.shape[:-1], device=state.device, dtype=state.dtype)
        return self.box.squash(self.decoder(torch.cat([state, z], -1)))

    def decode_repeated(self, state: torch.Tensor, n: int) -> torch.Tensor:
        """``n`` prior samples per state, ``(B, S) -> (B * n, A)``, rows grouped per state.

        Equal to ``decode(state.repeat_interleave(n, 0))`` without repeating the state.
        """
        z = self.sample_prior((state.shape[0] * n,), device=state.device, dtype=state.dtype)
        return self.box.squash(_mlp_repeated(self.decoder, state, z, n))

    def forward(
        self, state: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reconstruct ``action``: returns ``(reconstruction, mean, log_std)`` (reparameterized z)."""
        mean, log_std = self.encode(state, action)
        z = mean + log_std.exp() * torch.randn_like(mean)
        return self.decode(state, z), mean, log_std


class BCQPerturbation(nn.Module):
    """Perturbation actor xi: ``clamp(a + phi * half_range * tanh(MLP(s, a)), low, high)``.

    Args:
        state_dim: size of the state vector.
        action_low, action_high: the action box.
        phi: perturbation bound as a fraction of the half range (reference: 0.05).
        hidden: hidden width (paper: 256).
    """

    def __init__(self, state_dim: int, action_low, action_high, *, phi: float = 0.05, hidden: int = 256) -> None:
        super().__init__()
        self.box = ActionBox(action_low, action_high)
        if not phi >= 0:
            raise ValueError(f"BCQPerturbation: phi must be >= 0, got {phi}")
        self.phi = float(phi)
        self.state_dim, self.action_dim = state_dim, self.box.action_dim
        self.net = _mlp(state_dim + self.action_dim, self.action_dim, hidden)
        self.register_buffer("max_perturbation", self.phi * self.box.half_range)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Perturbed action, inside the box."""
        xi = torch.tanh(self.net(torch.cat([state, action], -1)))
        return self.box.clamp(torch.addcmul(action, self.max_perturbation, xi))

    def forward_repeated(self, state: torch.Tensor, action: torch.Tensor, n: int) -> torch.Tensor:
        """``forward(state.repeat_interleave(n, 0), action)`` without repeating the state."""
        xi = torch.tanh(_mlp_repeated(self.net, state, action, n))
        return self.box.clamp(torch.addcmul(action, self.max_perturbation, xi))


class BCQTwinCritic(nn.Module):
    """Twin (ensemble) critics Q_k(s, a), k = 0..num_qvalue_nets-1, as one module.

    Output shape ``(num_qvalue_nets, *batch, 1)``; member 0 is the paper's Q1 (used by the
    actor loss and by :class:`~gvfrl.agents.BCQPolicy`). Each member is its own MLP; the input
    concatenation is shared. Measured on a 2-core CPU (torch 2.14, 1280 rows, hidden 256), two
    plain ``addmm`` chains take half the time of a stacked-weight ``baddbmm`` or a ``vmap``
    over stacked parameters, hence separate members rather than a vmapped ensemble.

    Args:
        state_dim: size of the state vector.
        action_dim: size of the action.
        hidden: hidden width (paper: 256).
        num_qvalue_nets: number of critics (BCQ: 2).
    """

    def __init__(self, state_dim: int, action_dim: int, *, hidden: int = 256, num_qvalue_nets: int = 2) -> None:
        super().__init__()
        if num_qvalue_nets < 1:
            raise ValueError(f"BCQTwinCritic: num_qvalue_nets must be >= 1, got {num_qvalue_nets}")
        self.num_qvalue_nets = num_qvalue_nets
        self.state_dim, self.action_dim = state_dim, action_dim
        self.members = nn.ModuleList([_mlp(state_dim + action_dim, 1, hidden) for _ in range(num_qvalue_nets)])

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """All critics' values, shape ``(num_qvalue_nets, *batch, 1)``."""
        x = torch.cat([state, action], -1)
        return torch.stack([member(x) for member in self.members], 0)

    def q1(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The first critic only, shape ``(*batch, 1)``."""
        return self.members[0](torch.cat([state, action], -1))

    def forward_repeated(self, state: torch.Tensor, action: torch.Tensor, n: int) -> torch.Tensor:
        """``forward(state.repeat_interleave(n, 0), action)`` without repeating the state."""
        return torch.stack([_mlp_repeated(m, state, action, n) for m in self.members], 0)

    def q1_repeated(self, state: torch.Tensor, action: torch.Tensor, n: int) -> torch.Tensor:
        """``q1(state.repeat_interleave(n, 0), action)`` without repeating the state."""
        return _mlp_repeated(self.members[0], state, action, n)


@dataclass
class BCQNetworks:
    """The three BCQ networks built by :func:`make_bcq_networks`."""

    actor: BCQPerturbation
    qvalue: BCQTwinCritic
    vae: BCQVAE


def make_bcq_networks(
    state_dim: int,
    action_low=JACKAL_ACTION_LOW,
    action_high=JACKAL_ACTION_HIGH,
    hidden: int = 256,
    latent_dim: int = 4,
    *,
    action_flexibility: float = 0.05,
    latent_clip: float = 0.5,
    num_qvalue_nets: int = 2,
    device: torch.device | str | None = None,
) -> BCQNetworks:
    """Build the BCQ actor (perturbation), twin critics and VAE for a ``state_dim`` state.

    Defaults follow the paper appendix (hidden 256, latent 4, Jackal box) and the reference
    code (action_flexibility 0.05, latent clip 0.5, two critics).
    """
    if state_dim <= 0:
        raise ValueError(f"make_bcq_networks: state_dim must be positive, got {state_dim}")
    actor = BCQPerturbation(state_dim, action_low, action_high, phi=action_flexibility, hidden=hidden)
    qvalue = BCQTwinCritic(state_dim, actor.action_dim, hidden=hidden, num_qvalue_nets=num_qvalue_nets)
    vae = BCQVAE(state_dim, action_low, action_high, latent_dim=latent_dim, hidden=hidden, latent_clip=latent_clip)
    return BCQNetworks(actor.to(device), qvalue.to(device), vae.to(device))
