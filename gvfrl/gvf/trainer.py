"""GVF trainer: the offline update loop of Algorithm 2 on the shared run loop.

One training step (:meth:`GVFTrainer.update`):

1. feed: push transitions from the feeder into the replay buffer until it holds
   ``warmup + step * push_per_update`` pushed items, or with ``data_passes`` the share of
   ``data_passes`` passes over the data due by this step (:meth:`GVFTrainer._push_target`); rho
   is computed at write time by the discriminator as it is then;
2. the GVF learner's update (:class:`gvfrl.gvf.learner.GVFLearner`): the GVF update on a batch
   drawn proportionally to rho (``correction="resampling"``, the paper; the batch carries the
   buffer's mean rho) or a uniform batch for "weighting" / "none", then the discriminator
   update on a uniformly drawn batch.

The loop, CSV logs, checkpoints, the NaN stop and exact resume are the engine's
(:class:`gvfrl.training.RunLoop`). Checkpoints hold the models, optimizers, replay content
(indices and rho, sum tree, FIFO cursor), feeder position, the counters and every RNG state
(torch, numpy, python, CUDA, the replay sampler's generator), so that a killed offline run
resumed from its last checkpoint continues exactly as an uninterrupted run (deterministic on
CPU).

The Hydra app lives elsewhere (``python -m gvfrl.train``); this module takes the plain
dataclass :class:`GVFTrainConfig`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule

from ..data.importance import ImportanceRatio, rho_ess
from ..data.device_replay import make_offline_replay
from ..modules.networks import make_behavior_discriminator, make_gvf_predictor
from ..objectives.precision import precision_dtype
from ..training import (NonFiniteLossError, RunLoop, compile_step, generator_state, make_adam, restore_generator,
                        seed_everything)
from .feeders import OfflineFeeder
from .learner import GVFLearner, GVFLearnerConfig, make_proposal, make_target_policy
from .policies import check_dims
from ..data.frames import check_frame_lags

__all__ = ["GVFTrainConfig", "GVFTrainer", "NonFiniteLossError", "make_adam"]

#: what each step records in :attr:`GVFTrainer.history` (floats): the two losses and the
#: batch's rho_bar
HISTORY_KEYS = ("loss_gvf", "loss_behavior", "rho_bar")


@dataclass
class GVFTrainConfig(GVFLearnerConfig):
    """Configuration of :class:`GVFTrainer`: the learner's fields (:class:`GVFLearnerConfig`)
    plus the offline run's. [paper] = appendix, [choice] = ours (docs/gvf.md).

    Attributes:
        capacity: replay capacity in transitions [paper: 500k].
        warmup: items in the buffer before the first update [paper: 100k].
        batch_size: minibatch size of both updates [paper: 128].
        total_updates: training steps [paper: 5M GVF updates].
        flip: mirrored copies of every transition [paper].
        push_per_update: transitions pushed per update after warmup [choice: 1, reading
            the data in step with the updates as in Algorithm 2]. At the paper's scale (5M
            updates, ~3M transitions with the flip) 1 reads the data about 1.7 times; at a
            small update budget it reads only part of them (10k updates after a 5k warm-up
            read 15k of 36k transitions), hence ``data_passes``.
        data_passes: passes over the data (every transition, flipped copies included) the
            run reads: the push rate becomes ``(data_passes * n - warmup) / (total_updates - 1)``
            transitions per update (``n`` = the feeder's transitions; read before the last
            update), a fraction allowed
            [choice; 0 = off, ``push_per_update`` as given]. The rate follows
            ``total_updates``: extending a resumed run lowers it, and nothing more is pushed
            until the new schedule catches up with what was pushed.
        push_chunk: transitions per push (rho computed per chunk) [choice].
        cycle_data: start a new pass over the data when exhausted [choice].
        refresh_every: recompute all stored rho every this many updates, 0 = never [paper: 0].
        augment: image augmentations of the sampled batches beyond the flip, of
            ``shift`` (DrQ's random shift) and ``photometric`` (gamma/contrast/brightness), one
            draw per transition shared by s and s' (:mod:`gvfrl.data.augment`); ``flip`` may be
            listed too and means ``flip: true`` [choice: none, the paper's flip only]. Applied
            to the GVF batch and to the discriminator's batch, so that both networks see the
            same image distribution.
        frame_lags: the frames the predictor and the discriminator read, stacked as image
            channels, as lags in 10 Hz rows (:mod:`gvfrl.data.frames`) [paper: ``[0]``, the
            current frame; ``[0, 10]`` adds the frame 1 s earlier, docs/gvf.md]. Travels with
            ``predictor.pt`` and the policy file; closed loop stacks the same frames.
        image_hw: image size (H, W) [Jackal 60x120]; the train app reads it from the dataset.
        seed: global seed.
        log_every: CSV logging period in updates.
        checkpoint_every: checkpoint period in updates (0 = only at the end).
        history_size: step records kept in memory (``GVFTrainer.history``), newest last.
    """

    capacity: int = 500_000
    warmup: int = 100_000
    batch_size: int = 128
    total_updates: int = 5_000_000
    flip: bool = True
    push_per_update: int = 1
    data_passes: float = 0.0
    push_chunk: int = 128
    cycle_data: bool = True
    refresh_every: int = 0
    augment: Sequence[str] = ()
    frame_lags: Sequence[int] = (0,)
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
            "data_passes": self.data_passes >= 0,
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
        from ..data.augment import split_augmentations
        wants_flip, _ = split_augmentations(self.augment, "GVFTrainConfig.augment")
        if wants_flip and not self.flip:
            raise ValueError("GVFTrainConfig.augment lists 'flip' but flip is false: the flip is one setting "
                             "(augment=[flip, ...] means flip=true)")
        if self.data_passes > 1 and not self.cycle_data:
            raise ValueError(f"GVFTrainConfig: data_passes={self.data_passes} reads the data more than once, "
                             "which needs cycle_data=true")
        if self.data_passes and self.push_per_update != 1:
            raise ValueError(f"GVFTrainConfig: data_passes={self.data_passes} sets the push rate, so push_per_update "
                             f"must stay 1 (got {self.push_per_update}); set one of the two")
        if self.correction not in ("resampling", "weighting", "none"):
            raise ValueError(f"GVFTrainConfig.correction must be resampling/weighting/none, got {self.correction!r}")
        check_dims(self.tau_dims, len(self.tau_std), "GVFTrainConfig.tau_dims")
        check_frame_lags(self.frame_lags, "GVFTrainConfig.frame_lags")


class GVFTrainer(RunLoop):
    """Trains the GVF predictor and the behavior discriminator (Algorithm 2) on the run loop.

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
        device: ``auto | cpu | cuda | cuda:N``: the networks, optimizers and updates (the
            replay gathers on the host and the batch is copied over).
        compile, cudagraphs: ``torch.compile`` of the update step, CUDA graphs around it
            (:func:`gvfrl.training.compile_step`).

    Use :meth:`offline` to build everything from a processed dataset.
    """

    exp_name = "gvf"
    RESUMABLE_CHANGES = ("total_updates", "log_every", "checkpoint_every", "history_size")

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
        device="cpu",
        compile: bool = False,
        cudagraphs: bool = False,
    ) -> None:
        self._init_loop(config=config, out_dir=out_dir, total=config.total_updates, log_every=config.log_every,
                        checkpoint_every=config.checkpoint_every, device=device)
        self.replay = replay
        self.feeder = feeder
        self.predictor = predictor.to(self.device)
        self.discriminator = discriminator.to(self.device)
        self.proposal = proposal if proposal is not None else make_proposal(config)
        self.learner = GVFLearner(config, self.predictor, self.discriminator, proposal=self.proposal,
                                  capturable=cudagraphs)
        self.gvf_loss, self.behavior_loss = self.learner.gvf_loss, self.learner.behavior_loss
        self.gvf_optim, self.behavior_optim = self.learner.gvf_optim, self.learner.behavior_optim
        self.gvf_names = self.learner.gvf_names
        self.compiled = bool(compile or cudagraphs)
        self._learn = compile_step(self._eager_learn if not self.compiled else self._graph_learn,
                                   compile=compile, cudagraphs=cudagraphs, device=self.device, where="GVFTrainer")
        self.pushed = 0
        if config.data_passes and getattr(feeder, "n_items", None) is None:
            raise ValueError(f"GVFTrainConfig.data_passes={config.data_passes}: the feeder "
                             f"({type(feeder).__name__}) has no fixed size (n_items); use push_per_update")
        #: transitions pushed per update after the warm-up (the mean rate of the schedule)
        self.push_rate = float(config.push_per_update) if not config.data_passes else \
            (self._push_target(max(self.total - 1, 1)) - config.warmup) / max(self.total - 1, 1)
        # the last `history_size` step records (HISTORY_KEYS), a ring of rows on the learner's
        # device: one preallocated tensor, so that a long run keeps no per-step allocation
        # alive (10,000 kept 0-d tensors fragmented glibc's heap: ~1 MB more each update with
        # three frames, docs/results_readable.md section 6); read with :attr:`history`
        self._trace = torch.zeros(max(int(config.history_size), 1), len(HISTORY_KEYS), device=self.device)
        self._traced = 0
        from ..data.augment import split_augmentations
        self.augmentations = split_augmentations(config.augment, "GVFTrainConfig.augment")[1]
        self.augment_generator = torch.Generator(device=self.device).manual_seed(config.seed + 7919)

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
        device="cpu",
        compile: bool = False,
        cudagraphs: bool = False,
        replay_storage: str = "host",
        replay_max_fraction: float = 0.8,
    ) -> "GVFTrainer":
        """Builds the offline trainer (Algorithm 2) on a processed dataset.

        Seeds python, numpy and torch with ``config.seed`` before creating the networks.
        ``replay_storage``: ``host`` (the memory-mapped dataset, batches gathered on the host
        and copied to ``device``), ``device`` (:class:`~gvfrl.data.DeviceOfflineReplay`: the
        dataset and the draw resident on ``device``) or ``auto`` (device when it is CUDA and
        the images fit in ``replay_max_fraction`` of its free memory).
        """
        seed_everything(config.seed)
        h, w = (int(v) for v in config.image_hw)
        n_phi = len(config.cumulants) * len(config.gammas)
        c_in = len(config.frame_lags)
        if predictor is None:
            predictor = make_gvf_predictor(h, w, n_phi, light=config.light, channels_last=config.channels_last,
                                           in_channels=c_in)
        if discriminator is None:
            discriminator = make_behavior_discriminator(h, w, light=config.light, channels_last=config.channels_last,
                                                        action_dims=list(config.tau_dims), in_channels=c_in)
        proposal = make_proposal(config)
        importance = ImportanceRatio(
            discriminator,
            target_policy if target_policy is not None else make_target_policy(config),
            proposal,
            g_min=config.g_min,
            rho_range=config.rho_range,
        )
        from ..training import resolve_device
        replay = make_offline_replay(
            dataset,
            config.capacity,
            storage=replay_storage,
            device=resolve_device(device),
            max_fraction=replay_max_fraction,
            importance=importance,
            cumulant_keys=config.cumulants,
            flip=config.flip,
            generator=torch.Generator().manual_seed(config.seed),
            frame_lags=config.frame_lags,
        )
        feeder = OfflineFeeder(dataset, seed=config.seed, flip=config.flip, chunk_size=config.push_chunk, cycle=config.cycle_data)
        return cls(
            config, replay=replay, feeder=feeder, predictor=predictor, discriminator=discriminator,
            proposal=proposal, out_dir=out_dir, device=device, compile=compile, cudagraphs=cudagraphs,
        )

    # ------------------------------------------------------------- feeding
    def _feed(self) -> None:
        target = self._push_target(self.step)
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

    def _push_target(self, step: int) -> int:
        """Items pushed before update ``step + 1``: ``warmup + step * push_per_update``, or with
        ``data_passes`` the integer share ``warmup + step * (goal - warmup) // (total - 1)`` of
        ``goal = ceil(data_passes * n)`` items (exact: the goal is reached before the last update)."""
        cfg = self.config
        if not cfg.data_passes:
            return cfg.warmup + step * cfg.push_per_update
        goal = math.ceil(cfg.data_passes * self.feeder.n_items)
        if goal <= cfg.warmup or self.total <= 0:
            return cfg.warmup
        return cfg.warmup + min(step, self.total - 1) * (goal - cfg.warmup) // max(self.total - 1, 1)

    def planned_passes(self) -> float | None:
        """Passes over the data the whole run will read (the push target of the last update over
        one pass, before rounding to whole chunks); None for a feeder of no fixed size."""
        n_items = getattr(self.feeder, "n_items", None)
        if not n_items:
            return None
        return self._push_target(max(self.total - 1, 0)) / n_items

    def data_read(self) -> dict:
        """How much of the data the run has read: ``pushed`` transitions, the ``push_rate`` per
        update and, for a feeder of fixed size, ``data_passes_read`` (pushed / one pass)."""
        out = {"pushed": int(self.pushed), "push_rate": float(self.push_rate)}
        n_items = getattr(self.feeder, "n_items", None)
        if n_items:
            out["data_passes_read"] = self.pushed / n_items
        return out

    def rho_stats(self) -> dict:
        """The buffer's stored rho now: its mean ``rho_bar`` (1 for an exact ratio whose target
        policy the data cover), ``rho_ess`` (Kish's effective sample size as a fraction of the
        buffer, :func:`~gvfrl.data.rho_ess`) and ``rho_at_clip`` (the fraction at the upper end
        of ``rho_range``). docs/gvf.md, "How much of the data rho uses"."""
        rho = self.replay.stored_rho().to(torch.float64)
        top = float(self.config.rho_range[1])
        return {"rho_bar": float(rho.mean()), "rho_ess": rho_ess(rho),
                "rho_at_clip": float((rho >= top * (1 - 1e-6)).to(torch.float64).mean())}

    # ------------------------------------------------------------- updates
    def _eager_learn(self, gvf_batch, behavior_batch):
        return self.learner.update(gvf_batch, behavior_batch, check=self.check_finite)

    def _graph_learn(self, gvf_batch, behavior_batch):
        return self.learner.update(gvf_batch, behavior_batch)

    def _to_device(self, batch: TensorDictBase) -> TensorDictBase:
        """A host-gathered batch copied to the learner's device (pinned, non-blocking on CUDA)."""
        if self.device.type == "cpu" or getattr(self.replay, "device", None) == self.device:
            return batch
        return batch.pin_memory().to(self.device, non_blocking=True)

    def update(self) -> dict[str, torch.Tensor]:
        """Feeds the buffer, then one GVF and one discriminator update (the learner's)."""
        cfg = self.config
        self._feed()
        if cfg.refresh_every and self.step > 0 and self.step % cfg.refresh_every == 0:
            self.replay.refresh_rho()
        mode = "rho" if self.learner.resampling else "uniform"
        gvf_batch = self._to_device(self.replay.sample(cfg.batch_size, mode))
        behavior_batch = self._to_device(self.replay.sample(cfg.batch_size, "uniform", with_next=False))
        if self.augmentations:
            from ..data.augment import augment_batch
            gvf_batch = augment_batch(gvf_batch, self.augmentations, self.augment_generator)
            behavior_batch = augment_batch(behavior_batch, self.augmentations, self.augment_generator)
        metrics = self._learn(gvf_batch, behavior_batch)
        if self.compiled:  # no check inside the graph: checked after (deferred on accelerators)
            self.check_finite("loss_gvf", metrics["loss_gvf"])
            self.check_finite("loss_behavior", metrics["loss_behavior"])
        return metrics

    def after_step(self, metrics: dict, before: int) -> None:
        # copied into the ring (also out of a CUDA-graphed step's reused output memory)
        row = self._traced % len(self._trace)
        self._trace[row] = torch.stack([metrics[k].detach().reshape(()).float() for k in HISTORY_KEYS])
        self._traced += 1
        self._last_record = dict(zip(HISTORY_KEYS, self._trace[row].clone().unbind()))

    @property
    def history(self) -> list[dict[str, float]]:
        """The step records of this process, oldest first, at most ``history_size`` (the newest):
        ``{"loss_gvf", "loss_behavior", "rho_bar"}`` as floats (one host read of the ring)."""
        n, size = self._traced, len(self._trace)
        rows = self._trace.cpu().tolist()
        order = range(n) if n <= size else [(n + i) % size for i in range(size)]
        return [dict(zip(HISTORY_KEYS, rows[i])) for i in order]

    def train_step(self) -> dict:
        """One GVF and one discriminator update; returns ``loss_gvf``, ``loss_behavior``,
        ``rho_bar`` as 0-d tensors (read them with ``float``)."""
        super().train_step()
        return self._last_record

    def log_metrics(self, metrics: dict) -> dict[str, float]:
        rows = self.learner.log_rows(metrics)
        rows["rho_bar"] = self.replay.rho_bar
        rows["rho_ess"] = self.replay.rho_ess
        rows["buffer_size"] = len(self.replay)
        return rows

    # --------------------------------------------------------- checkpoints
    def learner_state(self) -> dict:
        return {
            "pushed": self.pushed,
            "gvf_loss": self.gvf_loss.state_dict(),
            "behavior_loss": self.behavior_loss.state_dict(),
            **self.learner.optim_state(),
            "replay": self.replay.state_dict(),
            "feeder": self.feeder.state_dict(),
            "augment_rng": generator_state(self.augment_generator),
        }

    def load_learner_state(self, state: dict) -> None:
        self.pushed = int(state["pushed"])
        self.gvf_loss.load_state_dict(state["gvf_loss"])
        self.behavior_loss.load_state_dict(state["behavior_loss"])
        self.learner.load_optim_state(state)
        self.replay.load_state_dict(state["replay"])
        self.feeder.load_state_dict(state["feeder"])
        if "augment_rng" in state:
            restore_generator(self.augment_generator, state["augment_rng"], "GVFTrainer augment generator")
