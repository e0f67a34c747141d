"""Off-policy TD loss for counterfactual general value functions (GVFs), as a TorchRL loss.

A GVF predicts the discounted sum of a cumulant c under a target policy tau with a constant
discount gamma. One predictor network outputs all predictions at once, ``phi`` of size
``n_cumulants * n_gammas``, cumulant-major (``[alpha@g0..gK, beta@g0..gK]``,
docs/conventions.md). For the transition (s, a, c', s') and prediction (k, j):

    y_kj     = sc_j * c'_k + gamma_j * (1 - terminated') * phi_kj(s')      (detached)
    delta_kj = y_kj - phi_kj(s)

with ``sc_j = 1 - gamma_j`` when ``scale_cumulant`` (default, a choice: every horizon then
predicts in the cumulant's range) and 1 otherwise. The TD target uses the current parameters
(Algorithm 1, line 13: "most recent parameters", no target network); ``delay_predictor=True``
instead reads phi(s') from target parameters (``target_predictor_params``) moved by
:class:`torchrl.objectives.SoftUpdate` / ``HardUpdate``.

Off-policy correction (``correction``):

* ``"resampling"`` (the paper, Algorithm 1 lines 11-12): the batch was drawn with probability
  rho_i / sum_j rho_j and each squared TD error is multiplied by the buffer's mean ratio
  rho_bar, so that the expected loss equals the importance-sampling estimate
  (1/n) sum_i rho_i delta_i^2. rho_bar is read from the input (key ``rho_bar``, scalar or
  per sample) or from the attribute :attr:`GVFLoss.rho_bar` (set it each step).
* ``"weighting"``: the batch was drawn uniformly; each squared TD error is multiplied by its
  own rho (key ``rho``).
* ``"none"``: no correction (on-policy data, or the biased baseline).

The per-sample loss is the sum over the n_phi predictions of ``distance(phi, y)`` (each
prediction is its own regression problem), times the correction weight, then reduced over
the batch (``reduction``: "mean", "sum" or "none").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey

from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import distance_loss

from .precision import autocast, check_autocast_dtype

__all__ = ["GVFLoss", "CORRECTIONS"]

CORRECTIONS = ("resampling", "weighting", "none")
_REDUCTIONS = ("mean", "sum", "none")


def reduce_per_sample(loss: torch.Tensor, reduction: str) -> torch.Tensor:
    """Reduces a per-sample loss of shape (*B,): mean, sum or none."""
    if reduction == "mean":
        return loss.mean()
    if reduction == "sum":
        return loss.sum()
    return loss


class GVFLoss(LossModule):
    """TD(0) loss for a vector of GVFs with importance resampling or weighting.

    Args:
        predictor (TensorDictModule): reads the state keys (its ``in_keys``, e.g. pixels,
            speed, last_action) and writes the predictions under the ``phi`` key, shape
            (*B, n_cumulants * n_gammas), cumulant-major.

    Keyword Args:
        gammas (sequence of float): discounts gamma_j in [0, 1), one per horizon.
        n_cumulants (int, optional): number of cumulants; inferred from ``("next",
            cumulant)`` when omitted.
        correction (str): "resampling" (default), "weighting" or "none".
        rho_bar (float, optional): mean importance ratio of the buffer for "resampling"
            when the input carries no ``rho_bar`` key; may be updated as an attribute.
        scale_cumulant (bool): multiply the cumulant by (1 - gamma_j). Default True (choice).
        delay_predictor (bool): bootstrap from target parameters instead of the current
            ones (default False: the paper uses no target network).
        fuse_next (bool): run s and s' through the predictor in one batched forward (only
            without delayed targets). Default False: on CPU the fused forward is slower,
            because backward then runs over both halves (bench/bench_gvf.py measures both).
        loss_function (str): "l2" (squared TD error, default), "l1" or "smooth_l1".
        reduction (str): "mean" (default), "sum" or "none".
        autocast_dtype (torch.dtype, optional): run the predictor's forwards under
            ``torch.autocast`` with this dtype (``torch.bfloat16``: AMX on recent CPUs);
            the predictions are cast back to float32 before the TD target and error.
            Default ``None``: plain float32.

    Returns (forward): a TensorDict with ``loss_gvf`` and detached diagnostics:
    ``td_errors`` (n_phi,) mean squared TD error of each prediction over the batch, ``rho_bar``
    (the factor used, 1.0 unless resampling) and ``phi_mean`` (n_phi,). The per-sample mean
    squared TD error is written into the input tensordict under the ``priority`` key
    ("td_error").

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> predictor = TensorDictModule(torch.nn.Linear(3, 4), in_keys=["observation"], out_keys=["phi"])
        >>> loss = GVFLoss(predictor, gammas=[0.0, 0.9], correction="weighting")
        >>> td = TensorDict({"observation": torch.randn(5, 3), "rho": torch.ones(5),
        ...     "next": {"observation": torch.randn(5, 3), "cumulant": torch.randn(5, 2),
        ...              "terminated": torch.zeros(5, 1, dtype=torch.bool)}}, [5])
        >>> loss(td)["loss_gvf"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys of :class:`GVFLoss` (rename with ``set_keys``).

        Attributes:
            cumulant: the cumulant c', read at ``("next", cumulant)``. Default "cumulant".
            terminated: termination flag at ``("next", terminated)``; continuation is
                ``1 - terminated``. Default "terminated".
            done: done flag at ``("next", done)``, used for the continuation only when
                ``terminated`` is absent (truncation must bootstrap). Default "done".
            phi: the predictor's output key. Default "phi".
            rho: per-sample importance ratio (weighting mode). Default "rho".
            rho_bar: optional buffer mean ratio (resampling mode). Default "rho_bar".
            priority: where the per-sample TD error is written. Default "td_error".
        """

        cumulant: NestedKey = "cumulant"
        terminated: NestedKey = "terminated"
        done: NestedKey = "done"
        phi: NestedKey = "phi"
        rho: NestedKey = "rho"
        rho_bar: NestedKey = "rho_bar"
        priority: NestedKey = "td_error"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_gvf", "td_errors", "rho_bar", "phi_mean"]

    predictor: TensorDictModule
    predictor_params: TensorDictParams
    target_predictor_params: TensorDictParams

    def __init__(
        self,
        predictor: TensorDictModule,
        *,
        gammas: Sequence[float],
        n_cumulants: int | None = None,
        correction: str = "resampling",
        rho_bar: float | None = None,
        scale_cumulant: bool = True,
        delay_predictor: bool = False,
        fuse_next: bool = False,
        loss_function: str = "l2",
        reduction: str = "mean",
        autocast_dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        check_autocast_dtype("GVFLoss", autocast_dtype)
        self.autocast_dtype = autocast_dtype
        gammas_t = torch.as_tensor(list(gammas), dtype=torch.float32)
        if gammas_t.ndim != 1 or gammas_t.numel() == 0:
            raise ValueError(f"GVFLoss: gammas must be a non-empty sequence, got {gammas!r}")
        if not ((gammas_t >= 0) & (gammas_t < 1)).all():
            raise ValueError(f"GVFLoss: every gamma must lie in [0, 1), got {list(gammas)}")
        if correction not in CORRECTIONS:
            raise ValueError(f"GVFLoss: correction must be one of {CORRECTIONS}, got {correction!r}")
        if reduction not in _REDUCTIONS:
            raise ValueError(f"GVFLoss: reduction must be one of {_REDUCTIONS}, got {reduction!r}")
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"GVFLoss: loss_function must be 'l2', 'l1' or 'smooth_l1', got {loss_function!r}")
        if n_cumulants is not None and n_cumulants < 1:
            raise ValueError(f"GVFLoss: n_cumulants must be >= 1, got {n_cumulants}")
        if not hasattr(predictor, "in_keys"):
            raise TypeError("GVFLoss: predictor must be a TensorDictModule (with in_keys/out_keys)")
        self.convert_to_functional(predictor, "predictor", create_target_params=delay_predictor)
        self.register_buffer("gammas", gammas_t)
        self.n_cumulants = n_cumulants
        self.correction = correction
        self.rho_bar = rho_bar
        self.scale_cumulant = scale_cumulant
        self.delay_predictor = delay_predictor
        self.fuse_next = fuse_next and not delay_predictor
        self.loss_function = loss_function
        self.reduction = reduction
        self._in_keys = None

    # ------------------------------------------------------------------ keys
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()

    def _set_in_keys(self) -> None:
        state_keys = list(self.predictor.in_keys)
        keys = [
            *state_keys,
            *[("next", k) if isinstance(k, str) else ("next", *k) for k in state_keys],
            ("next", self.tensor_keys.cumulant),
            ("next", self.tensor_keys.terminated),
        ]
        if self.correction == "weighting":
            keys.append(self.tensor_keys.rho)
        self._in_keys = list(dict.fromkeys(keys))

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, value):
        self._in_keys = value

    @property
    def n_gammas(self) -> int:
        """Number of discounts."""
        return self.gammas.numel()

    def gvf_names(self, cumulant_names: Sequence[str] = ("alpha", "beta")) -> list[str]:
        """Names of the predictions in phi order, e.g. ``["alpha@0.0", ..., "beta@0.95"]``."""
        return [f"{c}@{g:g}" for c in cumulant_names for g in self.gammas.tolist()]

    def make_value_estimator(self, value_type=None, **hyperparams):
        """Not used: the GVF TD(0) target is built in :meth:`forward` (one per discount)."""
        raise NotImplementedError(
            "GVFLoss builds its own vector TD(0) target; value estimators do not apply"
        )

    # -------------------------------------------------------------- helpers
    def _predict(self, tensordict: TensorDictBase, params: TensorDictBase) -> torch.Tensor:
        td = tensordict.select(*self.predictor.in_keys, strict=False)
        missing = [k for k in self.predictor.in_keys if k not in td.keys(True)]
        if missing:
            raise KeyError(f"GVFLoss: state keys {missing} missing from the input tensordict")
        with params.to_module(self.predictor), autocast(self.autocast_dtype, td.device or "cpu"):
            td = self.predictor(td)
        return td.get(self.tensor_keys.phi).to(torch.float32)

    def _phi_s_and_next(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        next_td = tensordict.get("next", None)
        if next_td is None:
            raise KeyError("GVFLoss: the input tensordict has no 'next' sub-tensordict")
        if self.fuse_next:
            keys = self.predictor.in_keys
            both = torch.cat([tensordict.select(*keys), next_td.select(*keys)], dim=0)
            phi_both = self._predict(both, self.predictor_params)
            n = tensordict.shape[0]
            return phi_both[:n], phi_both[n:].detach()
        phi = self._predict(tensordict, self.predictor_params)
        target_params = self.target_predictor_params if self.delay_predictor else self.predictor_params.data
        with torch.no_grad():
            phi_next = self._predict(next_td, target_params)
        return phi, phi_next

    def _continuation(self, tensordict: TensorDictBase) -> torch.Tensor:
        flag = tensordict.get(("next", self.tensor_keys.terminated), None)
        if flag is None:
            flag = tensordict.get(("next", self.tensor_keys.done), None)
        if flag is None:
            return torch.ones(tensordict.shape, dtype=torch.float32, device=tensordict.device)
        flag = flag.reshape(tensordict.shape)
        return 1.0 - flag.to(torch.float32)

    def _weights(self, tensordict: TensorDictBase, like: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor]:
        if self.correction == "none":
            return None, torch.ones((), dtype=like.dtype)
        if self.correction == "weighting":
            rho = tensordict.get(self.tensor_keys.rho, None)
            if rho is None:
                raise KeyError(f"GVFLoss(correction='weighting'): key {self.tensor_keys.rho!r} missing from the input")
            return rho.reshape(like.shape).to(like.dtype), torch.ones((), dtype=like.dtype)
        rho_bar = tensordict.get(self.tensor_keys.rho_bar, None)
        if rho_bar is None:
            if self.rho_bar is None:
                raise ValueError(
                    "GVFLoss(correction='resampling') needs rho_bar: put it in the input under "
                    f"{self.tensor_keys.rho_bar!r} or set loss.rho_bar"
                )
            rho_bar = torch.as_tensor(float(self.rho_bar), dtype=like.dtype)
        rho_bar = torch.as_tensor(rho_bar, dtype=like.dtype)
        if rho_bar.numel() == 1:
            rho_bar = rho_bar.reshape(())
            return rho_bar, rho_bar.detach()
        rho_bar = rho_bar.reshape(like.shape)
        return rho_bar, rho_bar.mean().detach()

    def td_target(self, cumulant: torch.Tensor, continuation: torch.Tensor, phi_next: torch.Tensor) -> torch.Tensor:
        """y = sc * c' + gamma * continuation * phi(s'), all of shape (B, n_c * n_g).

        Args:
            cumulant: (B, n_cumulants) cumulants c'.
            continuation: (B,) 1 - terminated.
            phi_next: (B, n_cumulants * n_gammas) detached predictions at s'.
        """
        n_g = self.n_gammas
        gam = self.gammas.to(phi_next.dtype)
        phi_next = phi_next.reshape(*phi_next.shape[:-1], -1, n_g)
        scale = (1.0 - gam) if self.scale_cumulant else torch.ones_like(gam)
        y = cumulant.unsqueeze(-1) * scale + gam * continuation[..., None, None] * phi_next
        return y.flatten(-2)

    # --------------------------------------------------------------- forward
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Computes ``loss_gvf`` on a batch of transitions (see the class docstring)."""
        if tensordict.ndim != 1:
            raise ValueError(f"GVFLoss: expected a 1-D batch of transitions, got batch_size {tuple(tensordict.shape)}")
        cumulant = tensordict.get(("next", self.tensor_keys.cumulant), None)
        if cumulant is None:
            raise KeyError(f"GVFLoss: key ('next', {self.tensor_keys.cumulant!r}) missing from the input")
        cumulant = cumulant.to(torch.float32)
        if cumulant.ndim == 1:
            cumulant = cumulant.unsqueeze(-1)
        n_c = self.n_cumulants if self.n_cumulants is not None else cumulant.shape[-1]
        if cumulant.shape[-1] != n_c:
            raise ValueError(f"GVFLoss: cumulant has {cumulant.shape[-1]} values, expected n_cumulants={n_c}")
        phi, phi_next = self._phi_s_and_next(tensordict)
        n_phi = n_c * self.n_gammas
        if phi.shape[-1] != n_phi:
            raise ValueError(
                f"GVFLoss: predictor writes {phi.shape[-1]} values under {self.tensor_keys.phi!r}, "
                f"expected n_cumulants * n_gammas = {n_c} * {self.n_gammas} = {n_phi}"
            )
        target = self.td_target(cumulant, self._continuation(tensordict), phi_next)
        delta = target - phi
        per_gvf = distance_loss(phi, target, self.loss_function)
        per_sample = per_gvf.sum(-1)
        weights, rho_bar_used = self._weights(tensordict, per_sample)
        if weights is not None:
            per_sample = per_sample * weights
        loss = reduce_per_sample(per_sample, self.reduction)
        with torch.no_grad():
            sq = delta.detach().pow(2)
            tensordict.set(self.tensor_keys.priority, sq.mean(-1))
        return TensorDict(
            {
                "loss_gvf": loss,
                "td_errors": sq.mean(0),
                "rho_bar": rho_bar_used,
                "phi_mean": phi.detach().mean(0),
            },
            batch_size=[],
        )
