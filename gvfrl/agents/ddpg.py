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

:func:`train` is the entry point of ``python -m gvfrl.train algo=gvf_ddpg env=torcs``; it
writes ``<out_dir>/ddpg/scalars/*.csv`` (TorchRL CSVLogger: ``train_*`` diagnostics,
``eval_<metric>_<road>`` and ``eval_<metric>_mean`` on the test tracks, Figs. 23-27),
``<out_dir>/lane_traces.csv`` (final evaluation, Fig. 28), ``<out_dir>/summary.json`` and
``<out_dir>/checkpoint.pt`` (resume: models, optimizers, replay content, env state and RNGs,
collector carrier, counters; a killed run started again with the same out_dir continues).
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential

from torchrl.collectors import Collector
from torchrl.objectives import DDPGLoss
from torchrl.record.loggers import CSVLogger

from ..data.importance import ImportanceRatio
from ..data.replay import TransitionReplay
from ..gvf.policies import LastActionGaussian, UniformBox
from ..objectives.precision import autocast, precision_dtype
from ..objectives.target_update import FusedSoftUpdate
from ..objectives.behavior import BehaviorLoss
from ..objectives.gvf import GVFLoss
from ..training_utils import make_adam, rng_state, save_atomic, set_rng_state, truncate_csv_logs
from .ddpg_config import DDPGAlgoConfig, check_algo_config, register_configs
from .ddpg_networks import make_actor_critic, make_gvf_modules, psi_from_phi
from .online import (
    EVAL_METRICS,
    PsiModule,
    UnbatchedPolicy,
    evaluate,
    make_online_env,
    make_ou_exploration,
    unwrapped_envs,
)

__all__ = ["OnlineDDPGAgent", "OnlineDDPGTrainer", "train", "register_configs", "DDPGAlgoConfig", "make_adam"]

IMAGE_HW = (64, 128)
#: Keys stored per transition in the replay buffer (root and "next").
ROOT_KEYS = ("pixels", "speed", "last_action", "action", "lowdim", "psi")
NEXT_KEYS = ("pixels", "speed", "last_action", "lowdim", "cumulant", "reward", "done", "terminated", "truncated")


class OnlineDDPGAgent(torch.nn.Module):
    """Networks, losses, optimizers and the update step of one agent.

    Args:
        cfg: a :class:`DDPGAlgoConfig` (or an OmegaConf node of it).
        max_speed_kmh: the env's top speed (speed normalization, psi's last entry).

    Attributes:
        predictor, discriminator: GVF modules (GVF-DDPG only, else None).
        actor, critic: TensorDictModules (actor writes ``action``, critic
            ``state_action_value``).
        ddpg_loss (DDPGLoss), gvf_loss (GVFLoss), behavior_loss (BehaviorLoss).
        target_updater (FusedSoftUpdate): moves the actor/critic targets by ``target_tau``.
    """

    def __init__(self, cfg, max_speed_kmh: float) -> None:
        super().__init__()
        check_algo_config(cfg)
        self.cfg = cfg
        self.agent = cfg.agent
        self.is_gvf = cfg.agent == "gvf_ddpg"
        self.speed_scale = 1.0 / float(max_speed_kmh)
        h, w = IMAGE_HW
        self.n_phi = len(cfg.cumulants) * len(cfg.gammas)
        self.predictor = self.discriminator = None
        self.low_precision = low_precision = precision_dtype(cfg.precision, "algo.precision")
        if self.is_gvf:
            self.predictor, self.discriminator = make_gvf_modules(
                h, w, self.n_phi, speed_scale=self.speed_scale, light=cfg.light, channels_last=cfg.channels_last)
            self.psi_module = PsiModule(self.predictor, self.speed_scale)
            self.proposal = UniformBox(list(cfg.eta_low), list(cfg.eta_high))
            self.target_policy = LastActionGaussian(list(cfg.tau_std))
            self.gvf_loss = GVFLoss(self.predictor, gammas=list(cfg.gammas), n_cumulants=len(cfg.cumulants),
                                    correction="resampling", scale_cumulant=cfg.scale_cumulant,
                                    autocast_dtype=low_precision)
            self.behavior_loss = BehaviorLoss(self.discriminator, self.proposal, autocast_dtype=low_precision)
            self.gvf_optim = make_adam(self.gvf_loss.parameters(), cfg.lr_gvf, cfg.fused_adam)
            self.behavior_optim = make_adam(self.behavior_loss.parameters(), cfg.lr_behavior, cfg.fused_adam)
        self.actor, self.critic = make_actor_critic(
            cfg.agent, n_psi=self.n_phi + 3, height=h, width=w, hidden=list(cfg.hidden), light=cfg.light,
            channels_last=cfg.channels_last, speed_scale=self.speed_scale, autocast_dtype=low_precision)
        self.ddpg_loss = DDPGLoss(self.actor, self.critic, delay_actor=True, delay_value=True)
        self.ddpg_loss.make_value_estimator(gamma=cfg.gamma)
        self.target_updater = FusedSoftUpdate(self.ddpg_loss, tau=cfg.target_tau)
        self.actor_optim = make_adam(self.ddpg_loss.actor_network_params.values(True, True), cfg.lr_actor, cfg.fused_adam)
        self.critic_optim = make_adam(self.ddpg_loss.value_network_params.values(True, True), cfg.lr_critic, cfg.fused_adam)

    # ------------------------------------------------------------ policies
    def deterministic_policy(self):
        """The actor (after psi for GVF-DDPG), accepting unbatched or batched observations."""
        inner = TensorDictSequential(self.psi_module, self.actor) if self.is_gvf else self.actor
        return UnbatchedPolicy(inner)

    def exploration_policy(self, action_spec):
        """The deterministic policy followed by the OU noise (clipped to the action box)."""
        ou = make_ou_exploration(action_spec, theta=self.cfg.ou_theta, sigma=self.cfg.ou_sigma, dt=self.cfg.ou_dt)
        return TensorDictSequential(self.deterministic_policy(), ou)

    def importance(self) -> ImportanceRatio | None:
        """The write-time rho transform (GVF-DDPG) or None."""
        if not self.is_gvf:
            return None
        return ImportanceRatio(self.discriminator, self.target_policy, self.proposal, g_min=self.cfg.g_min,
                               rho_range=list(self.cfg.rho_range))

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
    def update(self, replay: TransitionReplay) -> dict[str, Any]:
        """One update of every learner (see the module docstring); returns diagnostics."""
        cfg = self.cfg
        record: dict[str, Any] = {}
        uniform = replay.sample(cfg.batch_size, "uniform")
        if self.is_gvf:
            self.gvf_loss.rho_bar = replay.rho_bar
            gout = self.gvf_loss(replay.sample(cfg.batch_size, "rho"))
            self.gvf_optim.zero_grad(set_to_none=True)
            gout["loss_gvf"].backward()
            self.gvf_optim.step()
            bout = self.behavior_loss(uniform)
            self.behavior_optim.zero_grad(set_to_none=True)
            bout["loss_behavior"].backward()
            self.behavior_optim.step()
            record.update(loss_gvf=gout["loss_gvf"].detach(), td_errors=gout["td_errors"], rho_bar=gout["rho_bar"],
                          loss_behavior=bout["loss_behavior"].detach(), behavior_accuracy=bout["accuracy"])
            if not cfg.share_uniform_batch:
                uniform = replay.sample(cfg.batch_size, "uniform")
        dout = self.ddpg_loss(self.ddpg_batch(uniform))
        self.actor_optim.zero_grad(set_to_none=True)
        self.critic_optim.zero_grad(set_to_none=True)
        (dout["loss_actor"] + dout["loss_value"]).backward()
        self.actor_optim.step()
        self.critic_optim.step()
        self.target_updater.step()
        record.update(loss_actor=dout["loss_actor"].detach(), loss_value=dout["loss_value"].detach(),
                      q_value=dout["pred_value"].detach(), target_value=dout["target_value"].detach())
        return record

    def optim_state(self) -> dict:
        """State of every optimizer."""
        names = ["actor_optim", "critic_optim"] + (["gvf_optim", "behavior_optim"] if self.is_gvf else [])
        return {n: getattr(self, n).state_dict() for n in names}

    def load_optim_state(self, state: dict) -> None:
        """Restores :meth:`optim_state`."""
        for n, s in state.items():
            getattr(self, n).load_state_dict(s)


# --------------------------------------------------------------------- helpers
def _select_transition(td: TensorDictBase) -> TensorDictBase:
    root = [k for k in ROOT_KEYS if k in td.keys()]
    nxt = [("next", k) for k in NEXT_KEYS if k in td.get("next").keys()]
    return td.select(*root, *nxt)


class _StorePsi:
    """psi(s), psi(s') from the predictor at write time (``psi_mode="stored"``)."""

    def __init__(self, agent: OnlineDDPGAgent) -> None:
        self.agent = agent

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        psi, psi_next = self.agent.compute_psi(td)
        td.set("psi", psi)
        td.get("next").set("psi", psi_next)
        return td


class OnlineDDPGTrainer:
    """The online training loop: collector, replay, updates, evaluation, logs, checkpoints.

    Args:
        algo: the ``algo`` config (:class:`DDPGAlgoConfig` fields).
        env_cfg: the ``env`` config (:class:`gvfrl.config.TorcsEnvConfig`).
        seed: run seed (networks, env, exploration, replay sampling).
        out_dir: where CSVs, traces and checkpoints go.
    """

    def __init__(self, algo, env_cfg, seed: int, out_dir: str | os.PathLike) -> None:
        check_algo_config(algo)
        self.cfg, self.env_cfg, self.seed = algo, env_cfg, int(seed)
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if algo.torch_threads:
            torch.set_num_threads(int(algo.torch_threads))
        torch.manual_seed(self.seed)
        np.random.seed(self.seed)
        random.seed(self.seed)
        self.low_dim = algo.agent == "ddpg_lowdim"
        self.agent = OnlineDDPGAgent(algo, env_cfg.max_speed_kmh)
        self.env = make_online_env(env_cfg, cumulants=list(algo.cumulants), low_dim=self.low_dim, seed=self.seed,
                                   num_envs=algo.num_envs)
        self.replay = TransitionReplay(algo.capacity, importance=self.agent.importance(),
                                       generator=torch.Generator().manual_seed(self.seed))
        self.store_psi = _StorePsi(self.agent) if (self.agent.is_gvf and algo.psi_mode == "stored") else None
        self.frames = 0
        self.updates = 0
        self.eval_roads = list(algo.eval_roads) if algo.eval_roads else list(env_cfg.test_roads)
        self._eval_envs: dict = {}
        self.logger = CSVLogger(exp_name="ddpg", log_dir=str(self.out_dir))
        self.scalars_dir = self.out_dir / "ddpg" / "scalars"
        self.policy = self.agent.exploration_policy(self.env.action_spec)
        self.collector = self._make_collector(algo.total_frames)
        self.wall_s = 0.0
        info = {"name": algo.name, "agent": algo.agent, "seed": self.seed, "gammas": list(algo.gammas)}
        (self.out_dir / "run_info.json").write_text(json.dumps(info))

    def _make_collector(self, total_frames: int) -> Collector:
        return Collector(self.env, self.policy, frames_per_batch=self.cfg.frames_per_batch,
                         total_frames=max(int(total_frames), self.cfg.frames_per_batch), trust_policy=True)

    # --------------------------------------------------------------- logs
    def _log(self, name: str, value, step: int) -> None:
        self.logger.log_scalar(name, float(value), step)

    def _log_record(self, record: dict) -> None:
        for key, value in record.items():
            if key == "td_errors":
                names = [f"{c}@{g:g}" for c in self.cfg.cumulants for g in self.cfg.gammas]
                for n, v in zip(names, value.tolist()):
                    self._log(f"train_td_error_{n}", v, self.frames)
                self._log("train_td_error_mean", value.mean(), self.frames)
            else:
                value = value.float().mean() if torch.is_tensor(value) else value
                self._log(f"train_{key}", value, self.frames)

    def run_evaluation(self, keep_traces: bool = False) -> dict:
        """Evaluates on the test tracks and logs ``eval_<metric>_<road>`` and ``..._mean``."""
        self.agent.eval()
        try:
            res = evaluate(self.agent.deterministic_policy(), self.env_cfg, self.eval_roads,
                           max_steps=self.cfg.eval_max_steps, seed=self.seed, low_dim=self.low_dim,
                           envs=self._eval_envs, keep_traces=keep_traces)
        finally:
            self.agent.train()
        for metric in EVAL_METRICS:
            vals = [res[r][metric] for r in self.eval_roads]
            for road, v in zip(self.eval_roads, vals):
                self._log(f"eval_{metric}_{road}", v, self.frames)
            self._log(f"eval_{metric}_mean", float(np.mean(vals)), self.frames)
        return res

    def _flush(self) -> None:
        for fd in getattr(self.logger.experiment, "files", {}).values():
            fd.flush()

    # ------------------------------------------------------------ training
    def _push(self, data: TensorDictBase) -> None:
        data = _select_transition(data.reshape(-1))
        if self.store_psi is not None:
            data = self.store_psi(data)
        if not self.agent.is_gvf:
            data.set("rho", torch.ones(data.shape))
        self.replay.extend(data)

    def train(self, max_frames: int | None = None) -> dict:
        """Runs until ``total_frames`` (or ``max_frames`` more frames); returns a summary."""
        cfg = self.cfg
        stop = cfg.total_frames if max_frames is None else min(cfg.total_frames, self.frames + max_frames)
        t0 = time.time()
        record = None
        if self.frames == 0 and cfg.eval_every:
            self.run_evaluation()
        for data in self.collector:
            self._push(data)
            n = data.numel()
            prev = self.frames
            self.frames += n
            if len(self.replay) >= cfg.warmup:
                for _ in range(n * cfg.updates_per_frame):
                    record = self.agent.update(self.replay)
                    self.updates += 1
            if record is not None and self.frames // cfg.log_every > prev // cfg.log_every:
                self._log_record(record)
                self._log("train_buffer_size", len(self.replay), self.frames)
            if cfg.eval_every and self.frames // cfg.eval_every > prev // cfg.eval_every and self.frames < cfg.total_frames:
                self.run_evaluation()
            if cfg.checkpoint_every and self.frames // cfg.checkpoint_every > prev // cfg.checkpoint_every:
                self.wall_s += time.time() - t0
                t0 = time.time()
                self.save_checkpoint()
            if self.frames >= stop:
                break
        self.wall_s += time.time() - t0
        if self.frames >= cfg.total_frames:
            return self.finish()
        self.save_checkpoint()
        return {"frames": self.frames, "updates": self.updates, "finished": False}

    def finish(self) -> dict:
        """Final evaluation with lane traces (Fig. 28), summary.json and a final checkpoint."""
        res = self.run_evaluation(keep_traces=True)
        with open(self.out_dir / "lane_traces.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["road", "step", "alpha", "speed_cmd"])
            for road in self.eval_roads:
                tr = res[road]["trace"]
                for i, (a, c) in enumerate(zip(tr["alpha"], tr["speed_cmd"])):
                    w.writerow([road, i, f"{a:.5f}", f"{c:.5f}"])
        summary = {
            "name": self.cfg.name, "agent": self.cfg.agent, "seed": self.seed, "frames": self.frames,
            "updates": self.updates, "wall_s": round(self.wall_s, 1), "finished": True,
            "final_eval": {r: {k: v for k, v in m.items() if k != "trace"} for r, m in res.items()},
        }
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
        self.save_checkpoint()
        self._flush()
        return summary

    # -------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """Everything for an exact continuation on CPU (see the module docstring)."""
        state = {
            "config": OmegaConf.to_container(OmegaConf.structured(self.cfg)) if not isinstance(self.cfg, dict) else self.cfg,
            "frames": self.frames, "updates": self.updates, "wall_s": self.wall_s,
            "agent": self.agent.state_dict(), "optim": self.agent.optim_state(),
            "ddpg_loss": self.agent.ddpg_loss.state_dict(),
            "env": pickle.dumps(unwrapped_envs(self.env)),
            "carrier": self.collector._carrier.clone(),
            "collector": {"frames": self.collector._frames, "iter": self.collector._iter},
            "rng": rng_state(),
            "replay": self.replay.state_dict() if self.cfg.checkpoint_replay else None,
        }
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict` into a freshly built trainer of the same config."""
        self.frames, self.updates = int(state["frames"]), int(state["updates"])
        self.wall_s = float(state.get("wall_s", 0.0))
        self.agent.load_state_dict(state["agent"])
        self.agent.ddpg_loss.load_state_dict(state["ddpg_loss"])
        self.agent.load_optim_state(state["optim"])
        if state["replay"] is not None:
            self.replay.load_state_dict(state["replay"])
        carrier = state["carrier"]
        if carrier.batch_dims == 0:  # written by a GymWrapper (unbatched) env, before num_envs
            carrier = carrier.unsqueeze(0)
        if carrier.batch_size != self.env.batch_size:
            raise ValueError(f"checkpoint's collector carrier has batch size {tuple(carrier.batch_size)}, "
                             f"the env {tuple(self.env.batch_size)} (algo.num_envs = {self.cfg.num_envs})")
        self._restore_envs(state["env"])
        self.collector = self._make_collector(self.cfg.total_frames - self.frames)
        self._restore_envs(state["env"])  # building the collector reset the envs
        self.collector._carrier.update(carrier)
        set_rng_state(state["rng"])

    def _restore_envs(self, blob: bytes) -> None:
        saved = pickle.loads(blob)
        saved = saved if isinstance(saved, list) else [saved]  # checkpoints of one unbatched env
        envs = unwrapped_envs(self.env)
        if len(saved) != len(envs):
            raise ValueError(f"checkpoint holds {len(saved)} env(s) but algo.num_envs = {len(envs)}")
        for env, state in zip(envs, saved):
            env.__dict__.update(state.__dict__)

    def save_checkpoint(self, name: str = "checkpoint.pt") -> Path:
        """Writes ``<out_dir>/<name>`` atomically and flushes the CSV logs."""
        self._flush()
        return save_atomic(self.state_dict(), self.out_dir / name)

    def resume(self) -> bool:
        """Loads ``<out_dir>/checkpoint.pt`` when present (dropping CSV rows logged after it)."""
        path = self.out_dir / "checkpoint.pt"
        if not path.exists():
            return False
        self.load_state_dict(torch.load(path, weights_only=False))
        for fd in getattr(self.logger.experiment, "files", {}).values():
            fd.close()
        self.logger.experiment.files = {}
        truncate_csv_logs(self.scalars_dir, self.frames)
        return True

    def close(self) -> None:
        """Shuts the collector down."""
        self.collector.shutdown()


def _out_dir(cfg) -> Path:
    out = OmegaConf.select(cfg, "out_dir", default=None)
    if out:
        return Path(str(out))
    try:
        from hydra.core.hydra_config import HydraConfig
        return Path(HydraConfig.get().runtime.output_dir)
    except Exception as err:  # noqa: BLE001 - not under Hydra and no out_dir
        raise ValueError("train(cfg): set cfg.out_dir (no Hydra run directory is available)") from err


def train(cfg) -> dict:
    """Trains the agent of ``cfg.algo`` on ``cfg.env`` (composed Hydra config); returns the summary.

    Reads ``cfg.algo`` (:class:`DDPGAlgoConfig`), ``cfg.env`` (TorcsEnvConfig), ``cfg.seed``
    and ``cfg.out_dir`` (or Hydra's run directory). Resumes from ``<out_dir>/checkpoint.pt``
    when it exists (unless ``cfg.resume`` is false); a finished run returns its stored
    summary.
    """
    out = _out_dir(cfg)
    done = out / "summary.json"
    if done.exists():
        return json.loads(done.read_text())
    seed = int(OmegaConf.select(cfg, "seed", default=0))
    trainer = OnlineDDPGTrainer(cfg.algo, cfg.env, seed, out)
    try:
        if bool(OmegaConf.select(cfg, "resume", default=True)):
            trainer.resume()
        return trainer.train()
    finally:
        trainer.close()
