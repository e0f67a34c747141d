"""Deployable BCQ policy: sample n candidate actions from the VAE, perturb them, keep the argmax of Q1."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

__all__ = ["BCQPolicy"]

#: exploration types under which the policy chooses deterministically (all but RANDOM and unset)
_DETERMINISTIC_TYPES = (
    ExplorationType.DETERMINISTIC,
    ExplorationType.MODE,
    ExplorationType.MEAN,
    ExplorationType.MEDIAN,
)


def _tensor_module(module: nn.Module) -> nn.Module:
    """The tensor-level network behind a TensorDictModule or a ``bcq_network`` adapter."""
    module = module.module if isinstance(module, TensorDictModule) else module
    inner = getattr(module, "bcq_network", None)
    return inner if isinstance(inner, nn.Module) else module


def _box_spec(action_key: NestedKey, *networks: nn.Module):
    for net in networks:
        box = getattr(net, "box", None)
        if box is not None and callable(getattr(box, "spec", None)):
            from torchrl.data import Composite

            return Composite({action_key: box.spec()}, shape=())
    return None


class BCQPolicy(TensorDictModuleBase):
    """BCQ action selection as a TensorDict module (usable in ``env.rollout`` and TorchRL collectors).

    For each state: repeat it ``num_samples`` times, decode candidate actions from the VAE's
    clipped prior, perturb them with the actor xi, evaluate Q1 and write the best candidate to
    ``action_key``. Runs without gradient.

    Randomness: under TorchRL's deterministic exploration types (``set_exploration_type(
    ExplorationType.DETERMINISTIC)``, also ``MODE``, ``MEAN``, ``MEDIAN``) the candidates are
    decoded from the VAE's fixed latents (``vae.fixed_latents(num_samples)``: z = 0 plus a
    quasi-random spread over the clipped prior), so the same state gives the same action
    whatever the RNG state. Otherwise (``RANDOM`` or unset) the latents are drawn from
    ``generator`` when given, else from torch's global RNG.

    Args:
        actor: perturbation actor ``actor(state, action) -> action``.
        qvalue: critics ``qvalue(state, action) -> (num_q, *batch, 1)``; member 0 (Q1) ranks.
        vae: VAE with ``decode(state, z=None) -> action`` (and ``fixed_latents`` /
            ``sample_prior`` for the deterministic / generator paths, as ``BCQVAE``).
        num_samples: candidates per state (default 10, the training target's count; the
            reference code uses 100 at deployment).
        state_key: key of the state vector (``"psi"`` for GVF-BCQ).
        action_key: key written (``"action"``: ``[steer rad, target speed m/s]`` on the Jackal).
        feature_extractor: optional TensorDictModule run first, writing ``state_key`` from raw
            observation keys (E2E-BCQ); its in_keys become the policy's in_keys.
        generator: optional ``torch.Generator`` (on the states' device) for the random latents.
        spec: output spec; default ``Composite({action_key: Bounded(box)})`` from the networks' box.

    :meth:`from_loss` (or ``BCQLoss.policy()``) builds it with a loss's keys and extractor.
    """

    def __init__(
        self,
        actor: nn.Module,
        qvalue: nn.Module,
        vae: nn.Module,
        *,
        num_samples: int = 10,
        state_key: NestedKey = "psi",
        action_key: NestedKey = "action",
        feature_extractor: TensorDictModuleBase | None = None,
        generator: torch.Generator | None = None,
        spec=None,
    ) -> None:
        super().__init__()
        if int(num_samples) < 1:
            raise ValueError(f"BCQPolicy: num_samples must be >= 1, got {num_samples}")
        self.actor = _tensor_module(actor)
        self.qvalue = _tensor_module(qvalue)
        self.vae = _tensor_module(vae)
        if not callable(getattr(self.vae, "decode", None)):
            raise TypeError(f"BCQPolicy: vae ({type(self.vae).__name__}) has no decode method")
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(f"BCQPolicy: generator must be a torch.Generator, got {type(generator).__name__}")
        self.num_samples = int(num_samples)
        self.state_key, self.action_key = state_key, action_key
        self.feature_extractor = feature_extractor
        self.generator = generator
        self.spec = spec if spec is not None else _box_spec(action_key, self.actor, self.vae)
        self.in_keys = list(feature_extractor.in_keys) if feature_extractor is not None else [state_key]
        self.out_keys = [action_key]
        self._fixed_latents: dict[tuple, torch.Tensor] = {}

    @classmethod
    def from_loss(cls, loss: nn.Module, num_samples: int | None = None, **kwargs) -> "BCQPolicy":
        """The policy on ``loss``'s online networks, with its state/action keys and extractor.

        ``num_samples`` defaults to the loss's ``num_action_samples``; ``kwargs`` go to the
        constructor (``generator``, ``spec``).
        """
        return cls(
            loss.actor_network,
            loss.qvalue_network,
            loss.vae_network,
            num_samples=num_samples or loss.num_action_samples,
            state_key=loss.tensor_keys.state,
            action_key=loss.tensor_keys.action,
            feature_extractor=loss.feature_extractor,
            **kwargs,
        )

    # ------------------------------------------------------------------ latents
    def _latents(self, rows: int, like: torch.Tensor, deterministic: bool) -> torch.Tensor | None:
        """``(rows * num_samples, latent_dim)`` latents grouped per state, or None (the VAE samples)."""
        n = self.num_samples
        if deterministic:
            fixed = getattr(self.vae, "fixed_latents", None)
            if not callable(fixed):
                raise TypeError(
                    f"BCQPolicy: deterministic exploration needs vae.fixed_latents(n); "
                    f"{type(self.vae).__name__} has none"
                )
            key = (n, like.device, like.dtype)
            z = self._fixed_latents.get(key)
            if z is None:
                z = self._fixed_latents[key] = fixed(n).to(device=like.device, dtype=like.dtype)
            return z.repeat(rows, 1)
        if self.generator is not None:
            sample = getattr(self.vae, "sample_prior", None)
            if not callable(sample):
                raise TypeError(
                    f"BCQPolicy: a generator needs vae.sample_prior(..., generator=); {type(self.vae).__name__} has none"
                )
            return sample((rows * n,), device=like.device, dtype=like.dtype, generator=self.generator)
        return None

    @torch.no_grad()
    def select_action(self, state: torch.Tensor, deterministic: bool | None = None) -> torch.Tensor:
        """Best of ``num_samples`` perturbed candidates for each state; ``(*batch, S) -> (*batch, A)``.

        ``deterministic``: fixed latents (True) or sampled ones (False); default: from TorchRL's
        current exploration type.
        """
        if deterministic is None:
            deterministic = exploration_type() in _DETERMINISTIC_TYPES
        batch = state.shape[:-1]
        flat = state.reshape(-1, state.shape[-1])
        n = self.num_samples
        z = self._latents(flat.shape[0], flat, deterministic)
        if all(callable(getattr(m, f, None)) for m, f in
               ((self.vae, "decode_repeated"), (self.actor, "forward_repeated"), (self.qvalue, "q1_repeated"))):
            decoded = self.vae.decode_repeated(flat, n) if z is None else self.vae.decode_repeated(flat, n, z)
            candidates = self.actor.forward_repeated(flat, decoded, n)
            q1 = self.qvalue.q1_repeated(flat, candidates, n)
        else:
            rep = flat.repeat_interleave(n, 0)
            candidates = self.actor(rep, self.vae.decode(rep) if z is None else self.vae.decode(rep, z))
            q1_fn = getattr(self.qvalue, "q1", None)
            q1 = q1_fn(rep, candidates) if callable(q1_fn) else self.qvalue(rep, candidates)[0]
        q1 = q1.reshape(-1, n)
        best = q1.argmax(-1)
        chosen = candidates.reshape(-1, n, candidates.shape[-1])[torch.arange(flat.shape[0]), best]
        return chosen.reshape(*batch, candidates.shape[-1])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``action_key`` (and the state key when an extractor runs) into ``tensordict``."""
        with torch.no_grad():
            if self.feature_extractor is not None:
                tensordict = self.feature_extractor(tensordict)
            state = tensordict.get(self.state_key, None)
            if state is None:
                raise KeyError(f"BCQPolicy: input has no state key {self.state_key!r}")
            tensordict.set(self.action_key, self.select_action(state))
        return tensordict
