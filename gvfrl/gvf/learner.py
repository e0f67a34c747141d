"""The GVF learner: predictor, behavior discriminator, their losses, optimizers and one update.

One copy of the update of Algorithms 1 and 2 (lines 11-17), used by the offline GVF trainer
(:class:`gvfrl.gvf.trainer.GVFTrainer`) and by GVF-DDPG (:class:`gvfrl.agents.ddpg.OnlineDDPGAgent`):

1. GVF update on a batch drawn proportionally to rho (``correction="resampling"``, the paper)
   with the TD loss scaled by the buffer's mean rho, which the batch carries as ``rho_bar``
   (from the sampler's total), or on a uniform batch for "weighting" / "none";
2. discriminator update on a uniformly drawn batch (half the actions replaced by eta samples).

The settings (:class:`GVFLearnerConfig`) are the same fields, under the same names, in the
offline ``algo.gvf`` section and in the GVF-DDPG ``algo`` section.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule

from ..data.importance import ImportanceRatio
from ..modules.networks import BehaviorNetwork
from ..objectives.behavior import BehaviorLoss
from ..objectives.gvf import GVFLoss
from ..objectives.precision import precision_dtype
from ..objectives.target_update import FusedSoftUpdate
from ..training.optim import make_adam
from .policies import LastActionGaussian, UniformBox, check_dims

__all__ = ["GVFLearnerConfig", "GVFLearner", "LEARNER_FIELDS", "make_target_policy", "make_proposal"]


@dataclass
class GVFLearnerConfig:
    """The GVF learner's settings. [paper] = appendix, [choice] = ours (docs/gvf.md).

    Attributes:
        gammas: discounts [choice for the Jackal: the paper does not print them].
        cumulants: fields forming the cumulant [paper: alpha, beta].
        correction: "resampling" [paper], "weighting" or "none".
        scale_cumulant: multiply c by (1 - gamma) [choice].
        tau_std: std of the last-action Gaussian target policy tau, in action units [choice].
        tau_dims: the action dimensions tau sets (indices into [steer, speed]); the others
            follow the behavior policy, so rho, tau's and eta's densities and the
            discriminator count only these [choice: both, ``[0, 1]``; ``[0]`` keeps the
            data's speed and corrects the steering only, docs/gvf.md].
        eta_low, eta_high: the uniform proposal eta of the discriminator [paper (Jackal):
            steer +-pi/2 rad, speed 0..1 m/s].
        g_min: discriminator output clamp [choice]; rho_range: rho clipping range [choice].
        lr_gvf, lr_behavior: Adam learning rates [paper: 1e-4].
        light: light feature extractor [choice]; channels_last: NHWC convolutions [speed];
        fused_adam: fused Adam kernels [speed]; fuse_next: one predictor forward over s and s'
        [speed; default off, see GVFLoss]; precision: "fp32" | "bf16" autocast of the
        networks [speed].
        gvf_target_rate: soft-update rate, per update, of a target copy of the predictor
            that the TD targets bootstrap from (theta' <- theta' + rate (theta - theta'));
            0 bootstraps from the current parameters [paper: 0, Algorithm 1 line 13, "most
            recent parameters"; a rate > 0 is a departure, docs/gvf.md].
    """

    gammas: Sequence[float] = (0.0, 0.5, 0.9, 0.95)
    cumulants: Sequence[str] = ("alpha", "beta")
    correction: str = "resampling"
    scale_cumulant: bool = True
    tau_std: Sequence[float] = (0.1, 0.1)
    tau_dims: Sequence[int] = (0, 1)
    eta_low: Sequence[float] = (-math.pi / 2, 0.0)
    eta_high: Sequence[float] = (math.pi / 2, 1.0)
    g_min: float = 1e-3
    rho_range: Sequence[float] = (0.0, 100.0)
    lr_gvf: float = 1e-4
    lr_behavior: float = 1e-4
    light: bool = False
    channels_last: bool = True
    fused_adam: bool = True
    fuse_next: bool = False
    precision: str = "fp32"
    gvf_target_rate: float = 0.0


#: the learner's field names (shared by the offline and the online configs).
LEARNER_FIELDS = tuple(f for f in GVFLearnerConfig.__dataclass_fields__)


def learner_config(cfg) -> GVFLearnerConfig:
    """The :class:`GVFLearnerConfig` fields of any config carrying them (dataclass or node)."""
    return GVFLearnerConfig(**{name: getattr(cfg, name) for name in LEARNER_FIELDS})


def make_target_policy(cfg) -> LastActionGaussian:
    """tau of a learner config: N(last action, tau_std^2) over ``tau_dims``."""
    return LastActionGaussian(list(cfg.tau_std), dims=list(cfg.tau_dims))


def make_proposal(cfg) -> UniformBox:
    """eta of a learner config: uniform on [eta_low, eta_high], its density over ``tau_dims``
    (the dimensions the discriminator reads)."""
    return UniformBox(list(cfg.eta_low), list(cfg.eta_high), dims=list(cfg.tau_dims))


def check_discriminator_dims(discriminator: torch.nn.Module, cfg) -> None:
    """Raises ValueError if a :class:`BehaviorNetwork` inside ``discriminator`` reads other action
    dimensions than ``cfg.tau_dims`` (its ratio would then not be tau's)."""
    want = check_dims(cfg.tau_dims, len(cfg.tau_std), "tau_dims")
    for module in discriminator.modules():
        if isinstance(module, BehaviorNetwork) and module.action_dims != want:
            raise ValueError(f"the behavior discriminator reads action dimensions "
                             f"{module.action_dims or 'all'} but tau_dims is {list(cfg.tau_dims)}: build it with "
                             f"action_dims=tau_dims (make_behavior_discriminator(..., action_dims=...))")


class GVFLearner(torch.nn.Module):
    """Predictor and discriminator with their losses and Adam optimizers (module docstring).

    Args:
        cfg: a :class:`GVFLearnerConfig` (or any object with its fields).
        predictor (TensorDictModule): writes ``phi``.
        discriminator (TensorDictModule): writes the behavior logit.
        proposal: eta (default: the config's uniform box); target_policy: tau (default: the
            config's last-action Gaussian).
        capturable: optimizers usable inside CUDA graphs.
    """

    def __init__(self, cfg, predictor: TensorDictModule, discriminator: TensorDictModule, *,
                 proposal=None, target_policy=None, capturable: bool = False) -> None:
        super().__init__()
        cfg = learner_config(cfg)
        self.cfg = cfg
        self.predictor, self.discriminator = predictor, discriminator
        check_discriminator_dims(discriminator, cfg)
        self.proposal = proposal if proposal is not None else make_proposal(cfg)
        self.target_policy = target_policy if target_policy is not None else make_target_policy(cfg)
        low = precision_dtype(cfg.precision)
        self.gvf_loss = GVFLoss(predictor, gammas=list(cfg.gammas), n_cumulants=len(cfg.cumulants),
                                correction=cfg.correction, scale_cumulant=cfg.scale_cumulant,
                                fuse_next=cfg.fuse_next, autocast_dtype=low,
                                delay_predictor=cfg.gvf_target_rate > 0)
        if not 0.0 <= cfg.gvf_target_rate <= 1.0:
            raise ValueError(f"gvf_target_rate = {cfg.gvf_target_rate}: must lie in [0, 1] (0 = no target network)")
        # the bootstrap target's soft update, after each GVF step (its parameters are in
        # gvf_loss's state_dict, so checkpoints carry them)
        self.gvf_target = None
        if cfg.gvf_target_rate > 0:
            self.gvf_target = FusedSoftUpdate(self.gvf_loss, tau=cfg.gvf_target_rate)
        self.behavior_loss = BehaviorLoss(discriminator, self.proposal, autocast_dtype=low)
        self.gvf_optim = make_adam(self.gvf_loss.parameters(), cfg.lr_gvf, cfg.fused_adam, capturable=capturable)
        self.behavior_optim = make_adam(self.behavior_loss.parameters(), cfg.lr_behavior, cfg.fused_adam,
                                        capturable=capturable)
        self.gvf_names = self.gvf_loss.gvf_names(list(cfg.cumulants))

    @property
    def resampling(self) -> bool:
        """Whether the GVF batch is drawn proportionally to rho (else uniformly)."""
        return self.cfg.correction == "resampling"

    def importance(self) -> ImportanceRatio:
        """The write-time rho of this learner's discriminator, tau and eta."""
        return ImportanceRatio(self.discriminator, self.target_policy, self.proposal, g_min=self.cfg.g_min,
                               rho_range=list(self.cfg.rho_range))

    def update(self, gvf_batch: TensorDictBase, behavior_batch: TensorDictBase,
               check: Callable[[str, torch.Tensor], None] | None = None) -> dict[str, torch.Tensor]:
        """One GVF and one discriminator update; their diagnostics as (detached) tensors.

        ``check(name, loss)`` runs before each backward (the run loop's NaN stop).
        """
        out = self.gvf_loss(gvf_batch)
        if check is not None:
            check("loss_gvf", out["loss_gvf"])
        self.gvf_optim.zero_grad(set_to_none=True)
        out["loss_gvf"].backward()
        self.gvf_optim.step()
        if self.gvf_target is not None:
            self.gvf_target.step()
        bout = self.behavior_loss(behavior_batch)
        if check is not None:
            check("loss_behavior", bout["loss_behavior"])
        self.behavior_optim.zero_grad(set_to_none=True)
        bout["loss_behavior"].backward()
        self.behavior_optim.step()
        return {"loss_gvf": out["loss_gvf"].detach(), "td_errors": out["td_errors"],
                "rho_bar": out["rho_bar"], "loss_behavior": bout["loss_behavior"].detach(),
                "behavior_accuracy": bout["accuracy"]}

    def log_rows(self, metrics: dict, prefix: str = "") -> dict[str, float]:
        """CSV rows of :meth:`update`'s metrics: one TD error per prediction, the losses."""
        rows = {f"{prefix}td_error_{n}": v for n, v in zip(self.gvf_names, metrics["td_errors"].tolist())}
        for key in ("loss_gvf", "loss_behavior", "behavior_accuracy", "rho_bar"):
            rows[f"{prefix}{key}"] = float(metrics[key])
        return rows

    def optim_state(self) -> dict:
        return {"gvf_optim": self.gvf_optim.state_dict(), "behavior_optim": self.behavior_optim.state_dict()}

    def load_optim_state(self, state: dict) -> None:
        self.gvf_optim.load_state_dict(state["gvf_optim"])
        self.behavior_optim.load_state_dict(state["behavior_optim"])
