"""GVF trainer: the update loop of Algorithms 1 and 2 with checkpoint/resume and CSV logs.

One training step (:meth:`GVFTrainer.train_step`):

1. feed: push transitions from the feeder into the replay buffer until it holds
   ``warmup + step * push_per_update`` pushed items (rho computed at write time by the
   discriminator as it is then);
2. GVF update on a batch drawn proportionally to rho (``correction="resampling"``, the
   paper) with the TD loss scaled by the buffer's mean rho (or a uniform batch for
   "weighting" / "none");
3. discriminator update on a uniformly drawn batch (half the actions replaced by eta
   samples).

Checkpoints hold the models, optimizers, replay content (indices and rho, sum tree, FIFO
cursor), feeder position, the counters and every RNG state (torch, numpy, python, the replay
sampler's generator), so that a killed offline run resumed from its last checkpoint continues
exactly as an uninterrupted run (deterministic on CPU). A non-finite loss saves a checkpoint
and raises :class:`NonFiniteLossError` naming the loss term and step.

The Hydra app lives elsewhere (``python -m gvfrl.train``); this module takes the plain
dataclass :class:`GVFTrainConfig`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule

from torchrl.record.loggers import CSVLogger

from ..data.importance import ImportanceRatio
from ..data.replay import OfflineReplay
from ..modules.networks import make_behavior_discriminator, make_gvf_predictor
from ..objectives.behavior import BehaviorLoss
from ..objectives.gvf import GVFLoss
from ..objectives.precision import precision_dtype
from .feeders import OfflineFeeder
from .policies import LastActionGaussian, UniformBox
from ..training_utils import make_adam, rng_state as _rng_state, set_rng_state as _set_rng_state
from ..training_utils import truncate_csv_logs as _truncate_csv_logs
from ..training_utils import flush_csv_logger, save_atomic

__all__ = ["GVFTrainConfig", "GVFTrainer", "NonFiniteLossError", "make_adam"]


@dataclass
class GVFTrainConfig:
    """Configuration of :class:`GVFTrainer`. [paper] = appendix, [choice] = ours (docs/gvf.md).

    Attributes:
        capacity: replay capacity in transitions [paper: 500k].
        warmup: items in the buffer before the first update [paper: 100k].
        batch_size: minibatch size of both updates [paper: 128].
        lr_gvf, lr_behavior: Adam learning rates [paper: 1e-4].
        total_updates: training steps [paper: 5M GVF updates].
        gammas: discounts [choice: the paper does not print the Jackal's four].
        cumulant_names: dataset fields forming the cumulant [paper: alpha, beta].
        correction: "resampling" [paper], "weighting" or "none".
        scale_cumulant: multiply c by (1 - gamma) [choice].
        tau_std: std of the last-action Gaussian target policy, (rad, m/s) [choice].
        eta_low, eta_high: uniform proposal box [paper: steer +-pi/2 rad, speed 0..1 m/s].
        g_min: discriminator output clamp [choice].
        rho_range: rho clipping range [choice].
        flip: mirrored copies of every transition [paper].
        push_per_update: transitions pushed per update after warmup [choice: 1, reading
            the data in step with the updates as in Algorithm 2].
        push_chunk: transitions per push (rho computed per chunk) [choice].
        cycle_data: start a new pass over the data when exhausted [choice].
        refresh_every: recompute all stored rho every this many updates, 0 = never [paper: 0].
        light: light feature extractor [choice].
        channels_last: NHWC convolutions [speed].
        fused_adam: fused Adam kernels [speed].
        fuse_next: one predictor forward over s and s' [speed; default off, see GVFLoss].
        precision: "fp32" (default) or "bf16": the networks' forwards (and so backwards)
            under bfloat16 autocast, weights, optimizer and loss arithmetic in float32
            [speed: 2-2.8x the update rate on CPUs with AMX; numerics differ slightly].
        image_hw: image size (H, W) [Jackal 60x120].
        seed: global seed.
        log_every: CSV logging period in updates.
        checkpoint_every: checkpoint period in updates (0 = only at the end).
        history_size: step records kept in memory (``GVFTrainer.history``), newest last.
    """

    capacity: int = 500_000
    warmup: int = 100_000
    batch_size: int = 128
    lr_gvf: float = 1e-4
    lr_behavior: float = 1e-4
    total_updates: int = 5_000_000
    gammas: Sequence[float] = (0.0, 0.5, 0.9, 0.95)
    cumulant_names: Sequence[str] = ("alpha", "beta")
    correction: str = "resampling"
    scale_cumulant: bool = True
    tau_std: Sequence[float] = (0.1, 0.1)
    eta_low: Sequence[float] = (-math.pi / 2, 0.0)
    eta_high: Sequence[float] = (math.pi / 2, 1.0)
    g_min: float = 1e-3
    rho_range: Sequence[float] = (0.0, 100.0)
    flip: bool = True
    push_per_update: int = 1
    push_chunk: int = 128
    cycle_data: bool = True
    refresh_every: int = 0
    light: bool = False
    channels_last: bool = True
    fused_adam: bool = True
    fuse_next: bool = False
    precision: str = "fp32"
    image_hw: Sequence[int] = (60, 120)
    seed: int = 0
    log_every: int = 100
    checkpoint_every: int = 10_000
    history_size: int = 10_000

    def __post_init__(self) -> None:
        checks = {
            "capacity": self.capacity >= 1,
            "warmup": 1 <= self.warmup <= self.capacity,
            "batch_size": self.batch_size >= 2,
            "lr_gvf": self.lr_gvf > 0,
            "lr_behavior": self.lr_behavior > 0,
            "total_updates": self.total_updates >= 0,
            "push_per_update": self.push_per_update >= 0,
            "push_chunk": self.push_chunk >= 1,
            "refresh_every": self.refresh_every >= 0,
            "log_every": self.log_every >= 1,
            "checkpoint_every": self.checkpoint_every >= 0,
            "history_size": self.history_size >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"GVFTrainConfig.{name} has an invalid value: {getattr(self, name)!r}")
        precision_dtype(self.precision, "GVFTrainConfig.precision")
        if self.correction not in ("resampling", "weighting", "none"):
            raise ValueError(f"GVFTrainConfig.correction must be resampling/weighting/none, got {self.correction!r}")


class NonFiniteLossError(FloatingPointError):
    """A loss term became NaN or Inf; a checkpoint was saved just before raising."""


class GVFTrainer:
    """Trains the GVF predictor and the behavior discriminator (Algorithms 1 and 2).

    Args:
        config (GVFTrainConfig): hyperparameters.
        replay: an :class:`~gvfrl.data.OfflineReplay` or :class:`~gvfrl.data.TransitionReplay`
            whose ``importance`` computes rho with ``discriminator``.
        feeder: an :class:`~gvfrl.gvf.feeders.OfflineFeeder` / ``OnlineFeeder``.
        predictor (TensorDictModule): writes ``phi``.
        discriminator (TensorDictModule): writes the behavior logit.
        proposal: eta (default: the config's uniform box).

    Keyword Args:
        out_dir (str or Path, optional): where checkpoints (``checkpoint.pt``) and CSV logs
            (``<out_dir>/gvf/scalars/*.csv``) go; None disables both.

    Use :meth:`offline` to build everything from a processed dataset.
    """

    def __init__(
        self,
        config: GVFTrainConfig,
        *,
        replay,
        feeder,
        predictor: TensorDictModule,
        discriminator: TensorDictModule,
        proposal=None,
        out_dir: str | os.PathLike | None = None,
    ) -> None:
        self.config = config
        self.replay = replay
        self.feeder = feeder
        self.predictor = predictor
        self.discriminator = discriminator
        self.proposal = proposal if proposal is not None else UniformBox(config.eta_low, config.eta_high)
        self.gvf_loss = GVFLoss(
            predictor,
            gammas=config.gammas,
            n_cumulants=len(config.cumulant_names),
            correction=config.correction,
            scale_cumulant=config.scale_cumulant,
            fuse_next=config.fuse_next,
            autocast_dtype=precision_dtype(config.precision),
        )
        self.behavior_loss = BehaviorLoss(discriminator, self.proposal,
                                          autocast_dtype=precision_dtype(config.precision))
        self.gvf_optim = make_adam(self.gvf_loss.parameters(), config.lr_gvf, config.fused_adam)
        self.behavior_optim = make_adam(self.behavior_loss.parameters(), config.lr_behavior, config.fused_adam)
        self.step = 0
        self.pushed = 0
        self.history: list[dict[str, float]] = []
        self.gvf_names = self.gvf_loss.gvf_names(config.cumulant_names)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.logger = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.logger = CSVLogger(exp_name="gvf", log_dir=str(self.out_dir))

    # ----------------------------------------------------------- factories
    @classmethod
    def offline(
        cls,
        config: GVFTrainConfig,
        dataset: TensorDictBase,
        *,
        predictor: TensorDictModule | None = None,
        discriminator: TensorDictModule | None = None,
        target_policy=None,
        out_dir: str | os.PathLike | None = None,
    ) -> "GVFTrainer":
        """Builds the offline trainer (Algorithm 2) on a processed dataset.

        Seeds torch with ``config.seed`` before creating the networks (when not given).
        """
        torch.manual_seed(config.seed)
        np.random.seed(config.seed)
        random.seed(config.seed)
        h, w = (int(v) for v in config.image_hw)
        n_phi = len(config.cumulant_names) * len(config.gammas)
        if predictor is None:
            predictor = make_gvf_predictor(h, w, n_phi, light=config.light, channels_last=config.channels_last)
        if discriminator is None:
            discriminator = make_behavior_discriminator(h, w, light=config.light, channels_last=config.channels_last)
        proposal = UniformBox(config.eta_low, config.eta_high)
        importance = ImportanceRatio(
            discriminator,
            target_policy if target_policy is not None else LastActionGaussian(config.tau_std),
            proposal,
            g_min=config.g_min,
            rho_range=config.rho_range,
        )
        replay = OfflineReplay(
            dataset,
            config.capacity,
            importance=importance,
            cumulant_keys=config.cumulant_names,
            flip=config.flip,
            generator=torch.Generator().manual_seed(config.seed),
        )
        feeder = OfflineFeeder(dataset, seed=config.seed, flip=config.flip, chunk_size=config.push_chunk, cycle=config.cycle_data)
        return cls(
            config, replay=replay, feeder=feeder, predictor=predictor, discriminator=discriminator,
            proposal=proposal, out_dir=out_dir,
        )

    # ------------------------------------------------------------- feeding
    def _feed(self) -> None:
        target = self.config.warmup + self.step * self.config.push_per_update
        while self.pushed < target:
            chunk = self.feeder.next_chunk()
            if chunk is None:
                break
            self.replay.extend(chunk)
            self.pushed += len(chunk)
        if len(self.replay) < min(self.config.warmup, self.config.batch_size) or len(self.replay) == 0:
            raise RuntimeError(
                f"GVFTrainer: the feeder is exhausted with {len(self.replay)} transitions in the buffer "
                f"(warmup {self.config.warmup}); not enough data to train"
            )

    # ------------------------------------------------------------- updates
    def _check_finite(self, name: str, value: torch.Tensor) -> None:
        if not torch.isfinite(value).all():
            path = self.save_checkpoint(name=f"nonfinite_step{self.step}.pt") if self.out_dir is not None else None
            where = f"; checkpoint saved to {path}" if path is not None else ""
            raise NonFiniteLossError(
                f"GVFTrainer: loss term {name!r} is {value.detach().flatten()[0].item()} at step {self.step}{where}"
            )

    def train_step(self) -> dict[str, float]:
        """One GVF update and one discriminator update; returns their scalar diagnostics."""
        cfg = self.config
        self._feed()
        if cfg.refresh_every and self.step > 0 and self.step % cfg.refresh_every == 0:
            self.replay.refresh_rho()
        if cfg.correction == "resampling":
            self.gvf_loss.rho_bar = self.replay.rho_bar
            batch = self.replay.sample(cfg.batch_size, "rho")
        else:
            batch = self.replay.sample(cfg.batch_size, "uniform")
        out = self.gvf_loss(batch)
        self._check_finite("loss_gvf", out["loss_gvf"])
        self.gvf_optim.zero_grad(set_to_none=True)
        out["loss_gvf"].backward()
        self.gvf_optim.step()

        behavior_batch = self.replay.sample(cfg.batch_size, "uniform", with_next=False)
        bout = self.behavior_loss(behavior_batch)
        self._check_finite("loss_behavior", bout["loss_behavior"])
        self.behavior_optim.zero_grad(set_to_none=True)
        bout["loss_behavior"].backward()
        self.behavior_optim.step()

        record = {
            "loss_gvf": out["loss_gvf"].item(),
            "loss_behavior": bout["loss_behavior"].item(),
            "rho_bar": float(out["rho_bar"]),
        }
        self.step += 1
        if self.logger is not None and self.step % cfg.log_every == 0:
            self._log(record, out, bout)
        self.history.append(record)
        if len(self.history) > 2 * max(cfg.history_size, 1):
            del self.history[: len(self.history) - cfg.history_size]
        return record

    def _log(self, record: dict, out: TensorDictBase, bout: TensorDictBase) -> None:
        log = self.logger.log_scalar
        for name, value in zip(self.gvf_names, out["td_errors"].tolist()):
            log(f"td_error_{name}", value, self.step)
        log("loss_gvf", record["loss_gvf"], self.step)
        log("loss_behavior", record["loss_behavior"], self.step)
        log("behavior_accuracy", float(bout["accuracy"]), self.step)
        log("rho_bar", self.replay.rho_bar, self.step)
        log("buffer_size", len(self.replay), self.step)

    def train(self, n_updates: int | None = None, *, trace: bool = True) -> list[dict[str, float]] | None:
        """Runs until ``config.total_updates`` (or ``n_updates`` more steps).

        Checkpoints every ``checkpoint_every`` updates and at the end (when ``out_dir``).
        Returns the records of this call when ``trace`` (keep it False for long runs: the
        list grows with every step), else None.
        """
        cfg = self.config
        end = cfg.total_updates if n_updates is None else self.step + n_updates
        records: list[dict[str, float]] | None = [] if trace else None
        while self.step < end:
            record = self.train_step()
            if records is not None:
                records.append(record)
            if self.out_dir is not None and cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0:
                self.save_checkpoint()
        if self.out_dir is not None and (not cfg.checkpoint_every or self.step % cfg.checkpoint_every):
            self.save_checkpoint()
        return records

    # --------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (see the module docstring)."""
        return {
            "config": dataclasses.asdict(self.config),
            "step": self.step,
            "pushed": self.pushed,
            "gvf_loss": self.gvf_loss.state_dict(),
            "behavior_loss": self.behavior_loss.state_dict(),
            "gvf_optim": self.gvf_optim.state_dict(),
            "behavior_optim": self.behavior_optim.state_dict(),
            "replay": self.replay.state_dict(),
            "feeder": self.feeder.state_dict(),
            "rng": _rng_state(),
        }

    #: config fields that may differ between a checkpoint and the run resuming it.
    RESUMABLE_CHANGES = ("total_updates", "log_every", "checkpoint_every", "history_size")

    def _check_config(self, saved: dict[str, Any]) -> None:
        def norm(v):
            return [norm(x) for x in v] if isinstance(v, (list, tuple)) else v

        current = dataclasses.asdict(self.config)
        diff = [
            f"{k}: checkpoint {saved.get(k)!r} != now {current[k]!r}"
            for k in current
            if k not in self.RESUMABLE_CHANGES and norm(saved.get(k)) != norm(current[k])
        ]
        if diff:
            raise ValueError("GVFTrainer: the checkpoint was written with another config: " + "; ".join(diff))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict` into this (freshly built, same-config) trainer.

        Raises ValueError naming the fields if the checkpoint's config differs (other than
        :attr:`RESUMABLE_CHANGES`).
        """
        self._check_config(state["config"])
        self.step = int(state["step"])
        self.pushed = int(state["pushed"])
        self.gvf_loss.load_state_dict(state["gvf_loss"])
        self.behavior_loss.load_state_dict(state["behavior_loss"])
        self.gvf_optim.load_state_dict(state["gvf_optim"])
        self.behavior_optim.load_state_dict(state["behavior_optim"])
        self.replay.load_state_dict(state["replay"])
        self.feeder.load_state_dict(state["feeder"])
        _set_rng_state(state["rng"])

    def save_checkpoint(self, name: str = "checkpoint.pt") -> Path:
        """Writes ``<out_dir>/<name>`` atomically and flushes the CSV logs; returns the path."""
        if self.out_dir is None:
            raise RuntimeError("GVFTrainer.save_checkpoint: no out_dir configured")
        flush_csv_logger(self.logger)
        return save_atomic(self.state_dict(), self.out_dir / name)

    def resume(self, path: str | os.PathLike | None = None) -> bool:
        """Loads ``path`` (default ``<out_dir>/checkpoint.pt``) if it exists; returns whether it did.

        CSV rows logged after the checkpoint's step (by a killed run) are dropped.
        """
        if path is None:
            if self.out_dir is None:
                raise RuntimeError("GVFTrainer.resume: no path and no out_dir")
            path = self.out_dir / "checkpoint.pt"
        path = Path(path)
        if not path.exists():
            return False
        state = torch.load(path, weights_only=False)
        self.load_state_dict(state)
        if self.logger is not None:
            for fd in getattr(self.logger.experiment, "files", {}).values():
                fd.close()
            self.logger.experiment.files = {}
            _truncate_csv_logs(self.out_dir / "gvf" / "scalars", self.step)
        return True
