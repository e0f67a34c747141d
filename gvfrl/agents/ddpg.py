"""Online GVF-DDPG (appendix B, Algorithm 1) and the DDPG-Image / DDPG-LowDim baselines.

Per environment step (``frames_per_batch = updates_per_frame = num_envs = 1``, the paper;
with ``num_envs = N`` the N envs step together and the N updates follow):

1. the collector (``torchrl.collectors.Collector``) steps the TORCS-like env on the
   training tracks (eq. 15 priority sampling inside the env) with the actor's action plus
   Ornstein-Uhlenbeck noise (theta 1.0, sigma 0.1, dt 0.01); for GVF-DDPG the actor reads
   psi = [phi(s), last_action, speed / max_speed] from the current predictor;
2. the transition enters the replay buffer (FIFO, 100k) and rho = tau / mu_hat is computed
   at write time by :class:`gvfrl.data.ImportanceRatio` with the current discriminator
   (lines 8-10; baselines store rho = 1);
3. after ``warmup`` (10k) transitions, GVF-DDPG updates
   a. the GVF predictor on a batch drawn with probability rho_i / sum rho_j, the TD loss
      scaled by the buffer mean rho_bar (:class:`gvfrl.objectives.GVFLoss`, lines 11-14);
   b. the behavior discriminator on a uniformly drawn batch
      (:class:`gvfrl.objectives.BehaviorLoss`, lines 15-17);
   c. actor and critic with TorchRL's ``DDPGLoss`` on a uniform batch (by default the same
      one as b.) whose psi(s), psi(s') are recomputed with the current predictor, in one
      no-gradient forward over s and s' together (``psi_mode="recompute"``; "stored" uses
      psi written at collection time); target networks of actor and critic follow
      ``FusedSoftUpdate(tau=0.001)`` (TorchRL's SoftUpdate in one fused call); the predictor gets no gradient from the DDPG losses.
   The baselines run only c., on their own observation keys.

:func:`gvfrl.agents.ddpg_trainer.train` is the entry point of ``python -m gvfrl.train
algo=gvf_ddpg env=torcs`` (:class:`~gvfrl.agents.ddpg_trainer.OnlineDDPGTrainer`, on the shared
run loop :class:`gvfrl.training.RunLoop`); it writes ``<out_dir>/ddpg/scalars/*.csv`` (TorchRL CSVLogger: ``train_*`` diagnostics,
``eval_<metric>_<road>`` and ``eval_<metric>_mean`` on the test tracks, Figs. 23-27),
``<out_dir>/lane_traces.csv`` (final evaluation, Fig. 28), ``<out_dir>/summary.json`` and
``<out_dir>/checkpoint.pt`` (resume: models, optimizers, replay content, env state and RNGs,
collector carrier, counters; a killed run started again with the same out_dir continues).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential

from torchrl.objectives import DDPGLoss

from ..data.importance import ImportanceRatio
from ..data.replay import TransitionReplay
from ..gvf.learner import GVFLearner
from ..objectives.precision import autocast, precision_dtype
from ..objectives.target_update import FusedSoftUpdate
from ..training import make_adam
from .ddpg_config import DDPGAlgoConfig, check_algo_config, register_configs
from .ddpg_networks import make_actor_critic, make_gvf_modules, psi_from_phi
from .online import PsiModule, UnbatchedPolicy, make_ou_exploration

__all__ = ["OnlineDDPGAgent", "OnlineDDPGTrainer", "train", "register_configs", "DDPGAlgoConfig", "make_adam",
           "IMAGE_HW", "ROOT_KEYS", "NEXT_KEYS"]

IMAGE_HW = (64, 128)
#: Keys stored per transition in the replay buffer (root and "next").
ROOT_KEYS = ("pixels", "speed", "last_action", "action", "lowdim", "psi")
NEXT_KEYS = ("pixels", "speed", "last_action", "lowdim", "cumulant", "reward", "done", "terminated", "truncated")


class OnlineDDPGAgent(torch.nn.Module):
    """Networks, losses, optimizers and the update step of one agent.

    Args:
        cfg: a :class:`DDPGAlgoConfig` (or an OmegaConf node of it).
        max_speed_kmh: the env's top speed (speed normalization, psi's last entry).
        device: where the networks, losses and optimizers live (the replay's batches must be
            there too); capturable: optimizers usable inside CUDA graphs.

    Attributes:
        predictor, discriminator: GVF modules (GVF-DDPG only, else None).
        actor, critic: TensorDictModules (actor writes ``action``, critic
            ``state_action_value``).
        gvf (GVFLearner): predictor and discriminator with their losses and optimizers, the
            same learner as the offline GVF trainer's (GVF-DDPG only, else None); its
            ``gvf_loss``, ``behavior_loss``, ``gvf_optim``, ``behavior_optim`` are also
            attributes of the agent.
        ddpg_loss (DDPGLoss).
        target_updater (FusedSoftUpdate): moves the actor/critic targets by
            ``target_update_rate``.
    """

    def __init__(self, cfg, max_speed_kmh: float, device="cpu", *, capturable: bool = False) -> None:
        super().__init__()
        check_algo_config(cfg)
        self.device = torch.device(device)
        self._compiled_learn = None
        self.cfg = cfg
        self.agent = cfg.agent
        self.is_gvf = cfg.agent == "gvf_ddpg"
        self.speed_scale = 1.0 / float(max_speed_kmh)
        h, w = IMAGE_HW
        self.n_phi = len(cfg.cumulants) * len(cfg.gammas)
        self.predictor = self.discriminator = None
        self.low_precision = low_precision = precision_dtype(cfg.precision, "algo.precision")
        self.gvf = None
        if self.is_gvf:
            self.predictor, self.discriminator = make_gvf_modules(
                h, w, self.n_phi, speed_scale=self.speed_scale, light=cfg.light, channels_last=cfg.channels_last,
                action_dims=list(cfg.tau_dims))
            self.predictor, self.discriminator = self.predictor.to(self.device), self.discriminator.to(self.device)
            self.psi_module = PsiModule(self.predictor, self.speed_scale)
            self.gvf = GVFLearner(cfg, self.predictor, self.discriminator, capturable=capturable)
            self.proposal, self.target_policy = self.gvf.proposal, self.gvf.target_policy
            self.gvf_loss, self.behavior_loss = self.gvf.gvf_loss, self.gvf.behavior_loss
            self.gvf_optim, self.behavior_optim = self.gvf.gvf_optim, self.gvf.behavior_optim
        self.actor, self.critic = make_actor_critic(
            cfg.agent, n_psi=self.n_phi + 3, height=h, width=w, hidden=list(cfg.hidden), light=cfg.light,
            channels_last=cfg.channels_last, speed_scale=self.speed_scale, autocast_dtype=low_precision)
        self.actor, self.critic = self.actor.to(self.device), self.critic.to(self.device)
        self.ddpg_loss = DDPGLoss(self.actor, self.critic, delay_actor=True, delay_value=True)
        self.ddpg_loss.make_value_estimator(gamma=cfg.gamma)
        self.target_updater = FusedSoftUpdate(self.ddpg_loss, tau=cfg.target_update_rate)
        self.actor_optim = make_adam(self.ddpg_loss.actor_network_params.values(True, True), cfg.lr_actor,
                                     cfg.fused_adam, capturable=capturable)
        self.critic_optim = make_adam(self.ddpg_loss.value_network_params.values(True, True), cfg.lr_critic,
                                      cfg.fused_adam, capturable=capturable)

    # ------------------------------------------------------------ policies
    def deterministic_policy(self):
        """The actor (after psi for GVF-DDPG), accepting unbatched or batched observations."""
        inner = TensorDictSequential(self.psi_module, self.actor) if self.is_gvf else self.actor
        return UnbatchedPolicy(inner, device=self.device)

    def exploration_policy(self, action_spec):
        """The deterministic policy followed by the OU noise (clipped to the action box)."""
        ou = make_ou_exploration(action_spec, theta=self.cfg.ou_theta, sigma=self.cfg.ou_sigma, dt=self.cfg.ou_dt)
        return TensorDictSequential(self.deterministic_policy(), ou)

    def importance(self) -> ImportanceRatio | None:
        """The write-time rho transform (GVF-DDPG) or None."""
        return self.gvf.importance() if self.is_gvf else None

    # -------------------------------------------------------------- psi
    @torch.no_grad()
    def compute_psi(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """psi(s) and psi(s') of a batch from the current predictor, one forward over both."""
        nxt = batch.get("next")
        pix = torch.cat([batch.get("pixels"), nxt.get("pixels")], 0)
        speed = torch.cat([batch.get("speed"), nxt.get("speed")], 0)
        last = torch.cat([batch.get("last_action"), nxt.get("last_action")], 0)
        with autocast(self.low_precision, pix.device):
            phi = self.predictor.module(pix, speed, last)
        psi = psi_from_phi(phi.to(torch.float32), last, speed, self.speed_scale)
        n = batch.shape[0]
        return psi[:n], psi[n:]

    def ddpg_batch(self, batch: TensorDictBase) -> TensorDictBase:
        """The input of ``ddpg_loss``: psi-based (GVF-DDPG) or the raw observation keys."""
        nxt = batch.get("next")
        next_keys = {k: nxt.get(k) for k in ("reward", "done", "terminated")}
        if self.is_gvf:
            if self.cfg.psi_mode == "recompute":
                psi, psi_next = self.compute_psi(batch)
            else:
                psi, psi_next = batch.get("psi"), nxt.get("psi")
            return TensorDict({"psi": psi, "action": batch.get("action"),
                               "next": TensorDict({"psi": psi_next, **next_keys}, batch.shape)}, batch.shape)
        keys = list(self.actor.in_keys)
        return TensorDict({**{k: batch.get(k) for k in keys}, "action": batch.get("action"),
                           "next": TensorDict({**{k: nxt.get(k) for k in keys}, **next_keys}, batch.shape)},
                          batch.shape)

    # ------------------------------------------------------------ updates
    def update(self, replay: TransitionReplay, check=None) -> dict[str, Any]:
        """One update of every learner (see the module docstring); diagnostics as tensors.

        Draws the batches, then runs :meth:`learn` (compiled when :meth:`compile_learn` was
        called). ``check(name, loss)``: the run loop's NaN stop, called before each backward
        in eager mode and on the outputs of a compiled step.
        """
        cfg = self.cfg
        uniform = replay.sample(cfg.batch_size, "uniform")
        gvf_batch = None
        ddpg_uniform = uniform
        if self.is_gvf:
            gvf_batch = replay.sample(cfg.batch_size, "rho" if self.gvf.resampling else "uniform")
            if not cfg.share_uniform_batch:
                ddpg_uniform = replay.sample(cfg.batch_size, "uniform")
        if self._compiled_learn is None:
            return self.learn(gvf_batch, uniform, ddpg_uniform, check)
        record = self._compiled_learn(gvf_batch, uniform, ddpg_uniform)
        if check is not None:
            for name in ("loss_gvf", "loss_behavior", "loss_actor", "loss_value"):
                if name in record:
                    check(name, record[name])
        return record

    def learn(self, gvf_batch, behavior_batch, ddpg_batch, check=None) -> dict[str, Any]:
        """The updates of one step on drawn batches: GVF and discriminator (GVF-DDPG), then
        actor and critic on psi computed after the GVF update, then the target networks."""
        record: dict[str, Any] = {}
        if self.is_gvf:
            record.update(self.gvf.update(gvf_batch, behavior_batch, check=check))
        dout = self.ddpg_loss(self.ddpg_batch(ddpg_batch))
        if check is not None:
            check("loss_actor", dout["loss_actor"])
            check("loss_value", dout["loss_value"])
        self.actor_optim.zero_grad(set_to_none=True)
        self.critic_optim.zero_grad(set_to_none=True)
        (dout["loss_actor"] + dout["loss_value"]).backward()
        self.actor_optim.step()
        self.critic_optim.step()
        self.target_updater.step()
        record.update(loss_actor=dout["loss_actor"].detach(), loss_value=dout["loss_value"].detach(),
                      q_value=dout["pred_value"].detach(), target_value=dout["target_value"].detach())
        return record

    def compile_learn(self, *, compile: bool = False, cudagraphs: bool = False) -> None:
        """``torch.compile`` (and CUDA graphs) of :meth:`learn`; both False: eager."""
        from ..training import compile_step
        if not (compile or cudagraphs):
            self._compiled_learn = None
            return
        self._compiled_learn = compile_step(lambda g, u, d: self.learn(g, u, d), compile=compile,
                                            cudagraphs=cudagraphs, device=self.device,
                                            where="OnlineDDPGAgent")

    def optim_state(self) -> dict:
        """State of every optimizer."""
        state = {"actor_optim": self.actor_optim.state_dict(), "critic_optim": self.critic_optim.state_dict()}
        if self.is_gvf:
            state.update(self.gvf.optim_state())
        return state

    def load_optim_state(self, state: dict) -> None:
        """Restores :meth:`optim_state`."""
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        if self.is_gvf:
            self.gvf.load_optim_state(state)




def __getattr__(name):  # the trainer and entry point live in ddpg_trainer (imported lazily)
    if name in ("OnlineDDPGTrainer", "train"):
        from . import ddpg_trainer
        return getattr(ddpg_trainer, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
