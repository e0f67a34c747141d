"""Networks of continuous BCQ (Fujimoto, Meger, Precup, ICML 2019) for gvfrl.

Three plain ``nn.Module`` s, all fed a state vector (``psi`` for GVF-BCQ, the shared image
feature vector for E2E-BCQ) and working on actions inside a box ``[low, high]`` (Jackal:
steering in rad ``[-pi/2, pi/2]``, target speed in m/s ``[0.1, 0.6]``, the named constant
:data:`JACKAL_ACTION_BOX`; :func:`make_bcq_networks` has no default box):

- :class:`BCQVAE`: the conditional VAE (generative model of the behavior policy),
- :class:`BCQPerturbation`: the perturbation actor xi(s, a),
- :class:`BCQTwinCritic`: the twin critics as one module (one MLP per critic).

Latents are drawn with ``torch.randn`` inside the modules on purpose: TorchRL runs loss
``forward`` and ``*_loss`` methods under deterministic exploration mode, where a probabilistic
module would return its mode instead of a sample.

The paper appendix (Figs. 12, 13) gives fully connected networks, hidden 256, ReLU, latent
dimension 4, actions clipped to the box. Choices where the paper is silent (constructor
arguments): two hidden layers per network (as the reference code), the tanh-affine map of the
decoder output into the box, the perturbation bound ``action_flexibility * (high - low) / 2``
(the reference's ``phi * max_action`` for a symmetric box; d3rlpy's name), latent clip 0.5 when
sampling without the encoder, the VAE's actions normalised to [-1, 1] (``normalize_actions``).

:meth:`BCQNetworks.tensordict_modules` gives the three networks as ``TensorDictModule`` s with
in/out keys; :class:`~gvfrl.objectives.BCQLoss` takes those and reads its state and action keys
from them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import math

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from ..modules.networks import mlp_no_grad

__all__ = [
    "ActionBox",
    "BCQVAE",
    "BCQPerturbation",
    "BCQTwinCritic",
    "BCQNetworks",
    "BCQTensorDictModules",
    "TwinCriticColumns",
    "make_bcq_networks",
    "JACKAL_ACTION_BOX",
    "JACKAL_ACTION_LOW",
    "JACKAL_ACTION_HIGH",
]

#: Jackal action box of the paper appendix: [steer (rad), target speed (m/s)].
JACKAL_ACTION_LOW = (-math.pi / 2, 0.1)
JACKAL_ACTION_HIGH = (math.pi / 2, 0.6)
#: ``(low, high)``: ``make_bcq_networks(11, *JACKAL_ACTION_BOX)``.
JACKAL_ACTION_BOX = (JACKAL_ACTION_LOW, JACKAL_ACTION_HIGH)


def reject_renamed(where: str, legacy: dict) -> None:
    """Raise on leftover keywords; ``phi`` (BCQ's perturbation range) was renamed ``action_flexibility``."""
    if "phi" in legacy:
        raise TypeError(
            f"{where}: 'phi' was renamed 'action_flexibility' (the perturbation range as a fraction "
            f"of the half range); pass action_flexibility={legacy['phi']!r}"
        )
    if legacy:
        raise TypeError(f"{where}: unexpected keyword argument(s) {sorted(legacy)}")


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

    def normalize(self, action: torch.Tensor) -> torch.Tensor:
        """Map the box affinely onto ``[-1, 1]`` per dimension: ``(a - centre) / half_range``."""
        return (action - self.centre) / self.half_range

    def spec(self):
        """The box as a TorchRL ``Bounded`` spec of shape ``(action_dim,)``, float32."""
        from torchrl.data import Bounded

        return Bounded(self.low, self.high, shape=self.low.shape, dtype=torch.float32, device=self.low.device)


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
        normalize_actions: feed the encoder ``box.normalize(a)`` (in [-1, 1]) and measure the
            reconstruction error (:meth:`reconstruction_error`) in those units, as d3rlpy does,
            so that ``kl_weight`` means the same for every box (default True). ``False``: raw
            action units, as the reference code and the paper's Jackal runs. The decoder's map
            into the box is the same either way, so a decoder trained in one mode decodes the
            same actions when loaded in the other. Not saved in the state dict.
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
        normalize_actions: bool = True,
    ) -> None:
        super().__init__()
        self.box = ActionBox(action_low, action_high)
        self.normalize_actions = bool(normalize_actions)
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
        if self.normalize_actions:
            action = self.box.normalize(action)
        mean, log_std = self.encoder(torch.cat([state, action], -1)).chunk(2, -1)
        return mean, log_std.clamp(*self.log_std_bounds)

    def reconstruction_error(self, reconstruction: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Squared error averaged over the action dimensions, shape ``(*batch,)``.

        In ``[-1, 1]`` units (``mean(((recon - a) / half_range) ** 2)``) when
        ``normalize_actions``, else in the action's own units (Jackal: rad^2 and (m/s)^2 mixed).
        """
        err = reconstruction - action
        if self.normalize_actions:
            err = err / self.box.half_range
        return err.pow(2).mean(-1)

    def sample_prior(
        self, batch_shape: Sequence[int], device=None, dtype=None, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """z ~ N(0, 1) clipped to ``[-latent_clip, latent_clip]``, shape ``(*batch_shape, latent_dim)``."""
        z = torch.randn(*batch_shape, self.latent_dim, device=device, dtype=dtype, generator=generator)
        return z.clamp_(-self.latent_clip, self.latent_clip)

    def fixed_latents(self, n: int) -> torch.Tensor:
        """``n`` fixed latents for deterministic action choice, shape ``(n, latent_dim)``.

        Row 0 is the prior's mode z = 0; the others are a scrambled Sobol sequence (seed 0)
        mapped through the quantile function of N(0, 1) truncated to ``[-latent_clip,
        latent_clip]``: distinct points of the interval the clipped prior covers, denser near 0
        (clipping instead would stack many of them on the bounds). Same values on every call and
        every machine.
        """
        if n < 1:
            raise ValueError(f"BCQVAE.fixed_latents: n must be >= 1, got {n}")
        z = torch.zeros(n, self.latent_dim, dtype=torch.float64)
        if n > 1:
            normal = torch.distributions.Normal(torch.tensor(0.0, dtype=torch.float64), 1.0)
            lo = normal.cdf(torch.tensor(-self.latent_clip, dtype=torch.float64))
            u = torch.quasirandom.SobolEngine(self.latent_dim, scramble=True, seed=0).draw(n - 1, dtype=torch.float64)
            z[1:] = normal.icdf(lo + u * (1.0 - 2.0 * lo))
        return z.clamp_(-self.latent_clip, self.latent_clip).to(self.box.low)

    def decode(self, state: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """Decode an action in the box; without ``z`` the clipped prior is sampled."""
        if z is None:
            z = self.sample_prior(state.shape[:-1], device=state.device, dtype=state.dtype)
        return self.box.squash(self.decoder(torch.cat([state, z], -1)))

    def decode_repeated(self, state: torch.Tensor, n: int, z: torch.Tensor | None = None) -> torch.Tensor:
        """``n`` decoded actions per state, ``(B, S) -> (B * n, A)``, rows grouped per state.

        Equal to ``decode(state.repeat_interleave(n, 0), z)`` without repeating the state; ``z``
        ``(B * n, latent_dim)`` in the same row order, sampled from the clipped prior when absent.
        """
        if z is None:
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
    """Perturbation actor xi: ``clamp(a + action_flexibility * half_range * tanh(MLP(s, a)), low, high)``.

    Args:
        state_dim: size of the state vector.
        action_low, action_high: the action box.
        action_flexibility: perturbation bound as a fraction of the half range (the paper's and
            reference code's ``phi``, d3rlpy's ``action_flexibility``; reference: 0.05).
        hidden: hidden width (paper: 256).
    """

    def __init__(
        self, state_dim: int, action_low, action_high, *, action_flexibility: float = 0.05, hidden: int = 256,
        **legacy,
    ) -> None:
        reject_renamed("BCQPerturbation", legacy)
        super().__init__()
        self.box = ActionBox(action_low, action_high)
        if not action_flexibility >= 0:
            raise ValueError(f"BCQPerturbation: action_flexibility must be >= 0, got {action_flexibility}")
        self.action_flexibility = float(action_flexibility)
        self.state_dim, self.action_dim = state_dim, self.box.action_dim
        self.net = _mlp(state_dim + self.action_dim, self.action_dim, hidden)
        self.register_buffer("max_perturbation", self.action_flexibility * self.box.half_range)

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


class TwinCriticColumns(nn.Module):
    """TensorDict view of :class:`BCQTwinCritic`: ``(state, action) -> (*batch, num_qvalue_nets)``.

    Column k is Q_k (column 0 is Q1), so the values fit a tensordict of batch ``*batch``.
    :class:`~gvfrl.objectives.BCQLoss` and :class:`~gvfrl.agents.BCQPolicy` unwrap it to the
    critic (``bcq_network``).
    """

    def __init__(self, critic: nn.Module) -> None:
        super().__init__()
        self.bcq_network = critic

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.bcq_network(state, action).squeeze(-1).movedim(0, -1)


@dataclass
class BCQTensorDictModules:
    """The BCQ networks as ``TensorDictModule`` s (see :meth:`BCQNetworks.tensordict_modules`)."""

    actor: TensorDictModule
    qvalue: TensorDictModule
    vae: TensorDictModule


@dataclass
class BCQNetworks:
    """The three BCQ networks built by :func:`make_bcq_networks`."""

    actor: BCQPerturbation
    qvalue: BCQTwinCritic
    vae: BCQVAE

    @property
    def box(self) -> ActionBox:
        """The action box the networks were built for (``box.low``, ``box.high``, ``box.spec()``)."""
        return self.actor.box

    def tensordict_modules(
        self, state_key: NestedKey = "observation", action_key: NestedKey = "action"
    ) -> BCQTensorDictModules:
        """The networks as ``TensorDictModule`` s reading ``state_key`` and ``action_key``.

        - actor: writes ``"perturbed_action"`` = xi(s, a), shape ``(*batch, A)``;
        - qvalue: writes ``"state_action_value"``, shape ``(*batch, num_qvalue_nets)`` (column 0 = Q1);
        - vae: writes ``("vae", "reconstruction")``, ``("vae", "mean")``, ``("vae", "log_std")``.

        They share their parameters with ``self``. Passed to :class:`~gvfrl.objectives.BCQLoss`,
        they set its ``state`` and ``action`` keys.
        """
        keys = [state_key, action_key]
        return BCQTensorDictModules(
            actor=TensorDictModule(self.actor, in_keys=keys, out_keys=["perturbed_action"]),
            qvalue=TensorDictModule(TwinCriticColumns(self.qvalue), in_keys=keys, out_keys=["state_action_value"]),
            vae=TensorDictModule(
                self.vae, in_keys=keys, out_keys=[("vae", "reconstruction"), ("vae", "mean"), ("vae", "log_std")]
            ),
        )


def _box_from(action_low, action_high, action_spec) -> tuple[torch.Tensor, torch.Tensor]:
    if action_spec is not None:
        if action_low is not None or action_high is not None:
            raise ValueError("make_bcq_networks: pass either action_low/action_high or action_spec, not both")
        from torchrl.data import Bounded

        if not isinstance(action_spec, Bounded):
            raise TypeError(
                f"make_bcq_networks: action_spec must be a bounded TorchRL spec (Bounded), got {type(action_spec).__name__}"
            )
        return action_spec.space.low.flatten().float().cpu(), action_spec.space.high.flatten().float().cpu()
    if action_low is None or action_high is None:
        raise ValueError(
            "make_bcq_networks: no action box: pass action_low and action_high (in the action's units; "
            "the paper's Jackal box is gvfrl.agents.JACKAL_ACTION_BOX) or action_spec=env.action_spec"
        )
    return action_low, action_high


def make_bcq_networks(
    state_dim: int,
    action_low=None,
    action_high=None,
    hidden: int = 256,
    latent_dim: int = 4,
    *,
    action_spec=None,
    action_flexibility: float = 0.05,
    normalize_actions: bool = True,
    latent_clip: float = 0.5,
    num_qvalue_nets: int = 2,
    device: torch.device | str | None = None,
    **legacy,
) -> BCQNetworks:
    """Build the BCQ actor (perturbation), twin critics and VAE for a ``state_dim`` state.

    The action box is required: ``action_low, action_high`` (per-dimension, in the action's
    units; Jackal: ``*JACKAL_ACTION_BOX``) or ``action_spec`` (a TorchRL ``Bounded`` spec,
    e.g. ``env.action_spec``). Defaults follow the paper appendix (hidden 256, latent 4) and
    the reference code (``action_flexibility`` 0.05, latent clip 0.5, two critics);
    ``normalize_actions`` (default True) is :class:`BCQVAE`'s: pass False for the paper's
    raw-unit VAE loss (the Jackal pipeline does).
    """
    reject_renamed("make_bcq_networks", legacy)
    if state_dim <= 0:
        raise ValueError(f"make_bcq_networks: state_dim must be positive, got {state_dim}")
    action_low, action_high = _box_from(action_low, action_high, action_spec)
    actor = BCQPerturbation(state_dim, action_low, action_high, action_flexibility=action_flexibility, hidden=hidden)
    qvalue = BCQTwinCritic(state_dim, actor.action_dim, hidden=hidden, num_qvalue_nets=num_qvalue_nets)
    vae = BCQVAE(state_dim, action_low, action_high, latent_dim=latent_dim, hidden=hidden, latent_clip=latent_clip,
                 normalize_actions=normalize_actions)
    return BCQNetworks(actor.to(device), qvalue.to(device), vae.to(device))
