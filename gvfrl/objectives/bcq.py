"""Continuous BCQ (Batch-Constrained deep Q-learning; Fujimoto, Meger, Precup, ICML 2019) as a TorchRL loss.

TorchRL has no BCQ loss; this one follows the style of ``torchrl/objectives/td3.py``.

One update on a batch of transitions (s, a, r, s', terminated):

- VAE: ``loss_vae = MSE(D(s, z), a) + kl_weight * KL(N(mu, sigma) || N(0, 1))`` with
  ``z = mu + sigma * eps``; both terms are averaged over their dimensions, as the reference code.
  The MSE is the VAE's ``reconstruction_error`` when it has one (``BCQVAE``: in [-1, 1] units
  when ``normalize_actions``), else in raw action units.
- Critic target: repeat s' ``num_action_samples`` times, decode actions from the clipped prior
  (online VAE: BCQ keeps no VAE target), perturb them with the *target* actor, evaluate the
  *target* critics, mix ``lmbda * min + (1 - lmbda) * max`` over the critics, take the max over
  the samples: ``y = r + not_terminated * gamma * max_j [lmbda min_k Q'_k + (1 - lmbda) max_k Q'_k]``.
- Critics: every critic regresses on y; ``loss_qvalue`` is the sum over critics.
- Actor: ``loss_actor = -Q_1(s, xi(s, D(s, z)))`` with z from the clipped prior.

Target networks (actor, critics) are moved by :class:`torchrl.objectives.SoftUpdate` (tau 0.005 in
the reference); call ``updater.step()`` after each optimizer step.

Gradient isolation: each ``loss_*`` term reaches only its own network (the decoded action of
the actor term and the critic parameters seen by the actor term are detached), so the three
terms can be summed and optimized by one optimizer, which is equivalent to the reference's three
Adam optimizers with equal learning rates.

E2E-BCQ: an optional ``feature_extractor`` (a ``TensorDictModule`` writing the state key from
raw observation keys, e.g. ``pixels``, ``speed``, ``last_action``) is shared by the VAE, the
actor and the critics. Which terms train it is ``extractor_losses`` (default ``("qvalue",
"vae")``: the actor term sees detached features, as in SAC-AE / DrQ, so the actor cannot
shape the representation to fool the critic). The next state's features are computed by the
same online extractor without gradient (a choice: no target extractor). When no term trains
the extractor, s and s' go through it in one forward pass.

One place for the keys and the box: networks given as ``TensorDictModule`` s (e.g.
``BCQNetworks.tensordict_modules``) set the ``state`` and ``action`` keys from their in_keys, an
extractor with one out_key sets the ``state`` key, the action box is the networks' own
(:attr:`BCQLoss.action_box`), and :meth:`BCQLoss.policy` builds the deployable policy with all of
them.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch, TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import _cache_values, distance_loss, ValueEstimators

from .precision import autocast, check_autocast_dtype

__all__ = ["BCQLoss"]

_EXTRACTOR_LOSSES = ("vae", "qvalue", "actor")


def _unwrap(module: nn.Module, name: str, required: tuple[str, ...]) -> nn.Module:
    """Return the tensor-level module and check its interface.

    A TensorDictModule gives its ``.module``; an adapter exposing ``bcq_network`` (e.g.
    ``gvfrl.agents.TwinCriticColumns``) gives that network.
    """
    if isinstance(module, TensorDictModule):
        module = module.module
    inner = getattr(module, "bcq_network", None)
    if isinstance(inner, nn.Module):
        module = inner
    if not isinstance(module, nn.Module):
        raise TypeError(f"BCQLoss: {name} must be an nn.Module, got {type(module).__name__}")
    for attr in required:
        if not callable(getattr(module, attr, None)):
            raise TypeError(f"BCQLoss: {name} ({type(module).__name__}) has no method '{attr}'")
    return module


def _keys_from_modules(named: dict[str, nn.Module]) -> dict[str, NestedKey]:
    """``{"state": ..., "action": ...}`` from the in_keys ``[state, action]`` of TensorDictModule networks."""
    found = {name: list(m.in_keys) for name, m in named.items() if isinstance(m, TensorDictModule)}
    if not found:
        return {}
    for name, keys in found.items():
        if len(keys) != 2:
            raise ValueError(f"BCQLoss: {name} as a TensorDictModule must read [state, action], got in_keys {keys}")
    distinct = {tuple(map(str, keys)) for keys in found.values()}
    if len(distinct) > 1:
        raise ValueError(f"BCQLoss: the networks' in_keys disagree: {found}")
    state, action = next(iter(found.values()))
    return {"state": state, "action": action}


class BCQLoss(LossModule):
    """Continuous BCQ loss.

    Args:
        actor_network (nn.Module): perturbation actor, ``actor(state, action) -> action`` inside
            the box (e.g. :class:`gvfrl.agents.BCQPerturbation`).
        qvalue_network (nn.Module): twin critics, ``qvalue(state, action) -> (num_q, *batch, 1)``
            (e.g. :class:`gvfrl.agents.BCQTwinCritic`); member 0 is Q1.
        vae_network (nn.Module): conditional VAE with ``forward(state, action) -> (recon, mean,
            log_std)`` and ``decode(state) -> action`` sampling the clipped prior (e.g.
            :class:`gvfrl.agents.BCQVAE`). A ``TensorDictModule`` wrapping any of these is
            unwrapped, and its in_keys ``[state, action]`` become the loss's ``state`` and
            ``action`` keys (the three must agree).

    Keyword Args:
        bounds (tuple of tensors, optional): action box ``(low, high)`` (Jackal: ``([-pi/2, 0.1],
            [pi/2, 0.6])``, rad and m/s). Only a check: the box is the networks' own
            (:attr:`action_box`); a different ``bounds`` raises.
        feature_extractor (TensorDictModuleBase, optional): shared extractor for E2E-BCQ, reading
            raw observation keys and writing the ``state`` key; applied to s and ("next", s).
            With exactly one out_key, that key becomes the ``state`` key.
        extractor_losses (tuple of str): the terms whose gradients train the extractor, a subset
            of ``("vae", "qvalue", "actor")``. Default ``("vae", "qvalue")`` (a choice).
        num_action_samples (int): decoded next actions per transition in the target (reference 10).
        lmbda (float): weight of the critics' min in the target mix (reference 0.75).
        kl_weight (float): weight of the KL term of the VAE loss (paper 0.5). It is relative to
            the VAE's reconstruction error, so its meaning depends on the action units: with
            ``BCQVAE(normalize_actions=True)`` (the default of ``make_bcq_networks``) the error is
            in [-1, 1] units and one value fits every box (d3rlpy's convention). In raw units
            (``normalize_actions=False``, the paper's Jackal runs) the error of dimension d is
            ``half_range_d ** 2`` times its normalised error, so a raw-unit weight ``w_raw``
            corresponds to ``w_raw / mean_d(half_range_d ** 2)`` in normalised units (exact when
            every dimension has the same half range; Jackal: 0.5 raw ~ 0.395 normalised).
        loss_function (str): critic regression loss, ``"l2"`` (reference), ``"l1"`` or ``"smooth_l1"``.
        delay_actor, delay_qvalue (bool): keep target copies of actor / critics (default True).
        reduction (str): ``"mean"`` (default), ``"sum"`` or ``"none"`` (per-transition losses).
        use_prioritized_weights (bool or "auto"): weight the per-transition losses by the
            ``priority_weight`` key when present (TorchRL's convention).
        autocast_dtype (torch.dtype, optional): run network forwards under ``torch.autocast``
            with this dtype (e.g. ``torch.bfloat16``: AMX on recent CPUs, tensor cores on GPU);
            parameters, optimizer state and the loss arithmetic stay float32. Default ``None``:
            plain float32, exact.
        autocast_scope (str): ``"target"`` (default): only the no-grad critic target (VAE
            samples, target actor, target critics on ``B * num_action_samples`` rows), where
            most of the work is and no gradient is affected; ``"all"``: every forward (and so
            the backwards too).

    The discount is set by :meth:`make_value_estimator` (``gamma``, default 0.99); only TD(0) is
    meaningful for BCQ's sampled-max target. Returns a TensorDict with ``loss_vae``,
    ``loss_qvalue``, ``loss_actor`` and detached diagnostics (``pred_value``, ``target_value``,
    ``state_action_value_actor``, ``kl``, ``recon``). Writes ``|Q_k - y|`` (max over critics) to
    the ``priority`` key of the input.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (rename with ``set_keys``).

        Attributes:
            state (NestedKey): the state vector fed to every network (``"psi"`` for GVF-BCQ; the
                extractor's output key for E2E-BCQ). Read at the root and under ``"next"``.
            action (NestedKey): the behavior action. Defaults to ``"action"``.
            reward (NestedKey): reward, read under ``"next"``. Defaults to ``"reward"``.
            done (NestedKey): done flag, read under ``"next"`` (not used by the TD(0) target,
                which bootstraps through truncations). Defaults to ``"done"``.
            terminated (NestedKey): true terminal flag, read under ``"next"``. Defaults to
                ``"terminated"``.
            priority (NestedKey): where ``|TD error|`` is written. Defaults to ``"td_error"``.
            priority_weight (NestedKey): importance weights of a prioritized buffer.
        """

        state: NestedKey = "psi"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    out_keys = [
        "loss_vae",
        "loss_qvalue",
        "loss_actor",
        "pred_value",
        "target_value",
        "state_action_value_actor",
        "kl",
        "recon",
    ]

    actor_network: nn.Module
    qvalue_network: nn.Module
    vae_network: nn.Module
    actor_network_params: TensorDictParams
    qvalue_network_params: TensorDictParams
    vae_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams
    target_vae_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: nn.Module,
        qvalue_network: nn.Module,
        vae_network: nn.Module,
        *,
        bounds: tuple[torch.Tensor, torch.Tensor] | None = None,
        feature_extractor: TensorDictModuleBase | None = None,
        extractor_losses: tuple[str, ...] = ("vae", "qvalue"),
        num_action_samples: int = 10,
        lmbda: float = 0.75,
        kl_weight: float = 0.5,
        loss_function: str = "l2",
        delay_actor: bool = True,
        delay_qvalue: bool = True,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
        autocast_dtype: torch.dtype | None = None,
        autocast_scope: str = "target",
    ) -> None:
        super().__init__()
        self.reduction = "mean" if reduction is None else reduction
        if self.reduction not in ("mean", "sum", "none"):
            raise ValueError(f"BCQLoss: reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        if int(num_action_samples) < 1:
            raise ValueError(f"BCQLoss: num_action_samples must be >= 1, got {num_action_samples}")
        if not 0.0 <= lmbda <= 1.0:
            raise ValueError(f"BCQLoss: lmbda must be in [0, 1], got {lmbda}")
        if kl_weight < 0:
            raise ValueError(f"BCQLoss: kl_weight must be >= 0, got {kl_weight}")
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"BCQLoss: loss_function must be 'l2', 'l1' or 'smooth_l1', got {loss_function!r}")
        bad = [name for name in extractor_losses if name not in _EXTRACTOR_LOSSES]
        if bad:
            raise ValueError(f"BCQLoss: extractor_losses entries must be in {_EXTRACTOR_LOSSES}, got {bad}")
        check_autocast_dtype("BCQLoss", autocast_dtype)
        if autocast_scope not in ("target", "all"):
            raise ValueError(f"BCQLoss: autocast_scope must be 'target' or 'all', got {autocast_scope!r}")
        self.autocast_dtype = autocast_dtype
        self.autocast_scope = autocast_scope
        self.use_prioritized_weights = use_prioritized_weights
        self.num_action_samples = int(num_action_samples)
        self.lmbda = float(lmbda)
        self.kl_weight = float(kl_weight)
        self.loss_function = loss_function
        self.extractor_losses = tuple(extractor_losses)
        self.delay_actor, self.delay_qvalue = delay_actor, delay_qvalue
        self._in_keys = None

        keys_from_modules = _keys_from_modules(
            {"actor_network": actor_network, "qvalue_network": qvalue_network, "vae_network": vae_network}
        )
        actor_network = _unwrap(actor_network, "actor_network", ())
        qvalue_network = _unwrap(qvalue_network, "qvalue_network", ())
        vae_network = _unwrap(vae_network, "vae_network", ("decode",))
        self._check_bounds(bounds, actor_network, vae_network)

        self.convert_to_functional(actor_network, "actor_network", create_target_params=delay_actor)
        self.convert_to_functional(qvalue_network, "qvalue_network", create_target_params=delay_qvalue)
        self.convert_to_functional(vae_network, "vae_network", create_target_params=False)
        self.feature_extractor = feature_extractor
        if feature_extractor is not None:
            if not isinstance(feature_extractor, TensorDictModuleBase):
                raise TypeError(
                    "BCQLoss: feature_extractor must be a TensorDictModule writing the state key, "
                    f"got {type(feature_extractor).__name__}"
                )
            out_keys = list(getattr(feature_extractor, "out_keys", []))
            if len(out_keys) == 1:
                if "state" in keys_from_modules and str(keys_from_modules["state"]) != str(out_keys[0]):
                    raise ValueError(
                        f"BCQLoss: the feature_extractor writes {out_keys[0]!r} but the networks read "
                        f"the state key {keys_from_modules['state']!r}"
                    )
                keys_from_modules.setdefault("state", out_keys[0])
        self.register_buffer("gamma", torch.tensor(0.99))
        if keys_from_modules:
            self.set_keys(**keys_from_modules)

    # ------------------------------------------------------------------ configuration
    @property
    def action_box(self) -> nn.Module | None:
        """The networks' action box (``low``, ``high``, ``spec()``): the actor's, else the VAE's; None if neither has one."""
        for net in (self.actor_network, self.vae_network):
            box = getattr(net, "box", None)
            if box is not None:
                return box
        return None

    def policy(self, num_samples: int | None = None, **kwargs):
        """The deployable :class:`gvfrl.agents.BCQPolicy` on this loss's online networks.

        It reads this loss's ``state`` key (or runs its feature extractor), writes its ``action``
        key, and its spec is the networks' action box. ``num_samples`` defaults to
        ``num_action_samples``; other keywords go to :class:`~gvfrl.agents.BCQPolicy`
        (e.g. ``generator``). The policy shares the parameters: build it once, it follows training.
        """
        from ..agents.bcq_policy import BCQPolicy

        return BCQPolicy.from_loss(self, num_samples=num_samples, **kwargs)

    def _check_bounds(self, bounds, actor: nn.Module, vae: nn.Module) -> None:
        boxes = [(name, getattr(net, "box", None)) for name, net in (("actor_network", actor), ("vae_network", vae))]
        boxes = [(name, box) for name, box in boxes if box is not None]
        if len(boxes) == 2:
            (_, a), (_, v) = boxes
            if a.low.shape != v.low.shape or not (torch.equal(a.low, v.low) and torch.equal(a.high, v.high)):
                raise ValueError(
                    f"BCQLoss: the actor_network box {a.low.tolist()}..{a.high.tolist()} differs from the "
                    f"vae_network box {v.low.tolist()}..{v.high.tolist()}"
                )
        if bounds is None:
            return
        low, high = (torch.as_tensor(b, dtype=torch.float32).flatten() for b in bounds)
        if low.shape != high.shape or not (high > low).all():
            raise ValueError(f"BCQLoss: bounds must be (low, high) with high > low, got {bounds}")
        for name, net in (("actor_network", actor), ("vae_network", vae)):
            box = getattr(net, "box", None)
            if box is None:
                continue
            if box.low.shape != low.shape or not (
                torch.allclose(box.low.cpu(), low) and torch.allclose(box.high.cpu(), high)
            ):
                raise ValueError(
                    f"BCQLoss: bounds {low.tolist()}..{high.tolist()} differ from the {name} box "
                    f"{box.low.tolist()}..{box.high.tolist()}"
                )
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)

    def make_value_estimator(self, value_type: ValueEstimators = None, **hyperparams):
        """Set the discount ``gamma`` of BCQ's TD(0) target (default 0.99). Returns ``self``."""
        if value_type is None:
            value_type = self.default_value_estimator
        if value_type != ValueEstimators.TD0:
            raise NotImplementedError(
                f"BCQLoss: only ValueEstimators.TD0 fits BCQ's sampled-max target, got {value_type}"
            )
        unknown = set(hyperparams) - {"gamma"}
        if unknown:
            raise TypeError(f"BCQLoss.make_value_estimator: unknown hyperparameters {sorted(unknown)}")
        gamma = float(hyperparams.get("gamma", 0.99))
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"BCQLoss: gamma must be in [0, 1], got {gamma}")
        self.value_type = value_type
        self.gamma.fill_(gamma)
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()

    def _set_in_keys(self):
        if self.feature_extractor is not None:
            obs_keys = list(self.feature_extractor.in_keys)
        else:
            obs_keys = [self.tensor_keys.state]
        keys = [
            self.tensor_keys.action,
            ("next", self.tensor_keys.reward),
            ("next", self.tensor_keys.terminated),
            *obs_keys,
            *[("next", k) if isinstance(k, str) else ("next", *k) for k in obs_keys],
        ]
        self._in_keys = list(dict.fromkeys(keys))

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values):
        self._in_keys = values

    @staticmethod
    def _bound_copy(module: nn.Module, params: TensorDictBase) -> nn.Module:
        """A copy of ``module`` whose parameters *are* ``params`` (shared storage, no swap per call).

        Soft updates, optimizer steps and ``load_state_dict`` act in place on ``params``, so the
        copy always sees the current values; the cache holding it is dropped on ``.to()``.
        """
        clone = copy.deepcopy(module)
        params.to_module(clone)
        return clone

    @property
    @_cache_values
    def _cached_target_actor(self) -> nn.Module:
        return self._bound_copy(self.actor_network, self.target_actor_network_params)

    @property
    @_cache_values
    def _cached_target_qvalue(self) -> nn.Module:
        return self._bound_copy(self.qvalue_network, self.target_qvalue_network_params)

    @property
    @_cache_values
    def _cached_detached_qvalue(self) -> nn.Module:
        return self._bound_copy(self.qvalue_network, self.qvalue_network_params.detach())

    # ------------------------------------------------------------------ building blocks
    def _get(self, tensordict: TensorDictBase, key, *, next_: bool = False) -> torch.Tensor:
        full = key if not next_ else (("next", key) if isinstance(key, str) else ("next", *key))
        value = tensordict.get(full, None)
        if value is None:
            raise KeyError(f"BCQLoss: the input tensordict has no key {full!r} (keys: {list(tensordict.keys(True))})")
        return value

    def states(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """State vectors ``(s, s')``, shape ``(B, state_dim)``; through the extractor when there is one.

        ``s`` carries gradient into the extractor iff some term trains it; ``s'`` never does.
        """
        if self.feature_extractor is None:
            return self._get(tensordict, self.tensor_keys.state), self._get(
                tensordict, self.tensor_keys.state, next_=True
            )
        keys = list(self.feature_extractor.in_keys)
        obs = tensordict.select(*keys, strict=True)
        nxt = tensordict.get("next").select(*keys, strict=True)
        key = self.tensor_keys.state
        if self.extractor_losses:
            state = self.feature_extractor(obs).get(key)
            with torch.no_grad():
                next_state = self.feature_extractor(nxt).get(key)
            return state, next_state
        with torch.no_grad():  # frozen extractor: one pass over s and s'
            both = self.feature_extractor(torch.cat([obs, nxt], 0)).get(key)
        return both.chunk(2, 0)

    def _autocast(self, like: torch.Tensor, scope: str):
        return autocast(self.autocast_dtype if self.autocast_scope == scope else None, like.device)

    def _state_for(self, state: torch.Tensor, term: str) -> torch.Tensor:
        if self.feature_extractor is not None and term not in self.extractor_losses:
            return state.detach()
        return state

    @staticmethod
    def _q1(critic: nn.Module, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        q1 = getattr(critic, "q1", None)
        return q1(state, action) if callable(q1) else critic(state, action)[0]

    def _decode_prior(self, state: torch.Tensor) -> torch.Tensor:
        return self.vae_network.decode(state)

    @staticmethod
    def _on_repeated(module: nn.Module, state: torch.Tensor, other: torch.Tensor, n: int) -> torch.Tensor:
        """``module(state.repeat_interleave(n, 0), other)``, through ``forward_repeated`` when the module has it."""
        fn = getattr(module, "forward_repeated", None)
        if callable(fn):
            return fn(state, other, n)
        return module(state.repeat_interleave(n, 0), other)

    def _decode_prior_repeated(self, state: torch.Tensor, n: int) -> torch.Tensor:
        fn = getattr(self.vae_network, "decode_repeated", None)
        if callable(fn):
            return fn(state, n)
        return self.vae_network.decode(state.repeat_interleave(n, 0))

    def next_state_value(self, next_state: torch.Tensor, next_action: torch.Tensor | None = None) -> torch.Tensor:
        """BCQ's bootstrap value of s', shape ``(B,)``, no gradient.

        Args:
            next_state: ``(B, state_dim)``.
            next_action: optional decoded actions for the repeated next states, shape
                ``(B * num_action_samples, action_dim)`` grouped per transition; sampled from the
                VAE's clipped prior when absent.
        """
        n = self.num_action_samples
        with torch.no_grad(), self._autocast(next_state, "target"):
            if next_action is None:
                next_action = self._decode_prior_repeated(next_state, n)
            next_action = self._on_repeated(self._cached_target_actor, next_state, next_action, n)
            q = self._on_repeated(self._cached_target_qvalue, next_state, next_action, n)
            q = q.squeeze(-1).float()  # (num_q, B * n)
            mixed = self.lmbda * q.min(0).values + (1.0 - self.lmbda) * q.max(0).values
            return mixed.view(-1, n).max(-1).values

    # ------------------------------------------------------------------ the three terms
    def vae_loss(self, tensordict: TensorDictBase, state: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
        """``MSE(recon, a) + kl_weight * KL``; returns ``(loss, {"kl", "recon"})``."""
        if state is None:
            state = self.states(tensordict)[0]
        state = self._state_for(state, "vae")
        action = self._get(tensordict, self.tensor_keys.action)
        recon, mean, log_std = (x.float() for x in self.vae_network(state, action))
        error_fn = getattr(self.vae_network, "reconstruction_error", None)
        recon_err = error_fn(recon, action) if callable(error_fn) else (recon - action).pow(2).mean(-1)
        kl = 0.5 * (mean.pow(2) + (2 * log_std).exp() - 1.0 - 2 * log_std).mean(-1)
        loss = recon_err + self.kl_weight * kl
        weights = self._maybe_get_priority_weight(tensordict)
        loss = self._reduce_loss(loss, weights=weights)
        return loss, {"kl": kl.detach().mean(), "recon": recon_err.detach().mean()}

    def qvalue_loss(
        self,
        tensordict: TensorDictBase,
        state: torch.Tensor | None = None,
        next_state: torch.Tensor | None = None,
        next_action: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, dict]:
        """Sum over critics of ``loss_function(Q_k(s, a), y)``; returns ``(loss, metadata)``."""
        if state is None or next_state is None:
            state, next_state = self.states(tensordict)
        state = self._state_for(state, "qvalue")
        action = self._get(tensordict, self.tensor_keys.action)
        reward = self._get(tensordict, self.tensor_keys.reward, next_=True).reshape(-1)
        terminated = self._get(tensordict, self.tensor_keys.terminated, next_=True).reshape(-1)
        if reward.shape[0] != state.shape[0] or terminated.shape[0] != state.shape[0]:
            raise ValueError(
                f"BCQLoss: ('next', reward) {tuple(reward.shape)} / ('next', terminated) "
                f"{tuple(terminated.shape)} do not match the batch of {state.shape[0]} transitions"
            )
        value = self.next_state_value(next_state, next_action)
        target = reward + (~terminated.bool()).to(value.dtype) * self.gamma * value
        pred = self.qvalue_network(state, action).squeeze(-1).float()  # (num_q, B)
        loss = distance_loss(pred, target.expand_as(pred), loss_function=self.loss_function).sum(0)
        weights = self._maybe_get_priority_weight(tensordict)
        loss = self._reduce_loss(loss, weights=weights)
        td_error = (pred.detach() - target).abs().max(0).values
        return loss, {
            "td_error": td_error,
            "pred_value": pred.detach().mean(),
            "target_value": target.detach().mean(),
        }

    def actor_loss(
        self,
        tensordict: TensorDictBase,
        state: torch.Tensor | None = None,
        decoded_action: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, dict]:
        """``-Q_1(s, xi(s, D(s, z)))`` with detached decoder output and critic parameters."""
        if state is None:
            state = self.states(tensordict)[0]
        state = self._state_for(state, "actor")
        if decoded_action is None:
            with torch.no_grad():
                decoded_action = self._decode_prior(state.detach())
        action = self.actor_network(state, decoded_action)
        q1 = self._q1(self._cached_detached_qvalue, state, action).squeeze(-1).float()
        loss = -q1
        weights = self._maybe_get_priority_weight(tensordict)
        loss = self._reduce_loss(loss, weights=weights)
        return loss, {"state_action_value_actor": q1.detach().mean()}

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """All three BCQ terms on a batch of transitions, sharing the extractor's features."""
        flat = tensordict.reshape(-1) if tensordict.batch_dims != 1 else tensordict
        with self._autocast(flat.get(self.tensor_keys.action), "all"):
            out, td_error = self._forward(flat)
        tensordict.set(self.tensor_keys.priority, td_error.reshape(tensordict.batch_size))
        return out

    def _forward(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, torch.Tensor]:
        state, next_state = self.states(tensordict)
        loss_vae, meta_vae = self.vae_loss(tensordict, state=state)
        loss_q, meta_q = self.qvalue_loss(tensordict, state=state, next_state=next_state)
        loss_actor, meta_actor = self.actor_loss(tensordict, state=state)
        td_error = meta_q.pop("td_error")
        out = TensorDict(loss_vae=loss_vae, loss_qvalue=loss_q, loss_actor=loss_actor, **meta_q, **meta_actor, **meta_vae)
        return out, td_error
