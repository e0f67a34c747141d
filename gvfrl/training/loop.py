"""The one run loop of every learner (GVF, GVF-BCQ, E2E-BCQ, GVF-DDPG, DDPG-Image, DDPG-LowDim).

A learner subclasses :class:`RunLoop`, calls :meth:`RunLoop._init_loop` from its constructor
and supplies

* :meth:`update`: one unit of work (an offline update; for the online learners one collector
  iteration and the updates that follow it), returning its metrics as tensors (no host
  sync), or an empty dict when nothing was learned (warm-up);
* :meth:`steps_of`: how far one unit advances the step counter (1 update; N frames);
* :meth:`learner_state` / :meth:`load_learner_state`: models, optimizers, replay content,
  data-source position and sampler generators;
* :meth:`log_metrics`: the CSV rows of a step's metrics (default: one per metric, the mean);
* optionally the hooks :meth:`on_train_start`, :meth:`after_step`, :meth:`on_train_end`.

The loop owns the rest, once for all learners: the step counter, the progress bar, CSV logging
(TorchRL ``CSVLogger``, ``<out_dir>/<exp_name>/scalars/<name>.csv``) every ``log_every`` steps
(metrics are read back to the host only then), checkpoints every ``checkpoint_every`` steps
and at the end, the NaN stop (:class:`NonFiniteLossError` naming the term and the step, with a
checkpoint ``nonfinite_step<N>.pt`` for inspection: on the CPU the state when the bad term was
found, before its own backward, although earlier parts of that step (a feed, the GVF update
when the discriminator's loss is the bad one) have run; on an accelerator the state at the
logging step that read the flag),
and exact resume: ``checkpoint.pt`` holds the learner state, the step and every RNG state
(python, numpy, torch, CUDA); :meth:`resume` refuses a checkpoint written with another
config (other than :attr:`RESUMABLE_CHANGES`) and drops CSV rows a killed run wrote after it.

Finite checks: on the CPU every checked term is tested at once (a host read costs nothing
there); on an accelerator the test is folded into a device flag and read at logging time, so
the step stays free of host syncs (the stop then names the first logging step that saw it).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch
from torchrl.record.loggers import CSVLogger
from tqdm.auto import tqdm

from .checkpoint import (close_csv_logger, flush_csv_logger, load_checkpoint, rng_state, save_atomic,
                         set_rng_state, truncate_csv_logs)
from .device import resolve_device

__all__ = ["RunLoop", "NonFiniteLossError", "crossed"]


class NonFiniteLossError(FloatingPointError):
    """A loss term became NaN or Inf; a checkpoint was saved just before raising."""


def crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in (before, after] (``every`` 0: never)."""
    return bool(every) and after // every > before // every


def _plain(value):
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _host(record):
    """A step's metrics with 0-d tensors read back as floats (others kept)."""
    if not isinstance(record, dict):
        return record
    return {k: float(v) if torch.is_tensor(v) and v.numel() == 1 else v for k, v in record.items()}


def config_dict(config) -> dict:
    """A dataclass, OmegaConf node or mapping as a plain dict (what checkpoints store)."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return _plain(dataclasses.asdict(config))
    try:
        from omegaconf import DictConfig, OmegaConf
        if isinstance(config, DictConfig):
            return _plain(OmegaConf.to_container(config, resolve=True))
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    return _plain(dict(config))


class RunLoop:
    """Base class of the trainers: the loop, logging, checkpoints, resume (module docstring)."""

    #: CSV experiment folder under ``out_dir`` and the progress bar's label.
    exp_name: str = "run"
    #: config fields that may differ between a checkpoint and the run resuming it.
    RESUMABLE_CHANGES: tuple[str, ...] = ("total_updates", "log_every", "checkpoint_every")
    #: the checkpoint's name for the learner's name of the step counter (for messages).
    step_name: str = "step"

    # ------------------------------------------------------------------ setup
    def _init_loop(self, *, config, out_dir=None, total: int, log_every: int, checkpoint_every: int,
                   device="cpu") -> None:
        self.config = config
        self.step = 0
        self.total = int(total)
        self.log_every = int(log_every)
        self.checkpoint_every = int(checkpoint_every)
        self.device = resolve_device(device)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.logger = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.logger = CSVLogger(exp_name=self.exp_name, log_dir=str(self.out_dir))
        self._nonfinite: torch.Tensor | None = None  # deferred finite flag (accelerators)
        self._nonfinite_names: list[str] = []

    @property
    def scalars_dir(self) -> Path | None:
        return None if self.out_dir is None else self.out_dir / self.exp_name / "scalars"

    # --------------------------------------------------------- learner hooks
    def update(self) -> dict[str, torch.Tensor]:
        """One unit of work; its metrics as tensors (empty: nothing learned this step)."""
        raise NotImplementedError

    def steps_of(self, metrics: dict) -> int:
        """How many steps one :meth:`update` advances the counter (default 1)."""
        return 1

    def learner_state(self) -> dict[str, Any]:
        raise NotImplementedError

    def load_learner_state(self, state: dict[str, Any]) -> None:
        raise NotImplementedError

    def log_metrics(self, metrics: dict[str, torch.Tensor]) -> dict[str, float]:
        """The CSV rows of one step's metrics: ``name -> value`` (default: each metric's mean)."""
        return {k: float(v.float().mean()) if torch.is_tensor(v) else float(v) for k, v in metrics.items()}

    def on_train_start(self) -> None:
        """Called by :meth:`train` before its first step."""

    def after_step(self, metrics: dict, before: int) -> None:
        """Called after each step with the counter's value before it (evaluations, history)."""

    def on_train_end(self, records: list | None):
        """Called when :meth:`train` stops; returns what ``train`` returns (default: records)."""
        if self.out_dir is not None and (not self.checkpoint_every or self.step % self.checkpoint_every):
            self.save_checkpoint()
        return records

    # ------------------------------------------------------------- the loop
    def check_finite(self, name: str, value: torch.Tensor) -> None:
        """NaN stop for one loss term (see the module docstring)."""
        if value.device.type == "cpu":
            if not bool(torch.isfinite(value).all()):
                self._raise_nonfinite(name, value)
            return
        bad = ~torch.isfinite(value.detach()).all()
        self._nonfinite = bad if self._nonfinite is None else self._nonfinite | bad
        if name not in self._nonfinite_names:
            self._nonfinite_names.append(name)

    def _check_deferred(self) -> None:
        if self._nonfinite is not None and bool(self._nonfinite):
            names = " or ".join(repr(n) for n in self._nonfinite_names)
            self._raise_nonfinite(names, torch.tensor(float("nan")), deferred=True)

    def _raise_nonfinite(self, name: str, value: torch.Tensor, deferred: bool = False) -> None:
        path = self.save_checkpoint(name=f"nonfinite_step{self.step}.pt") if self.out_dir is not None else None
        where = f"; checkpoint saved to {path}" if path is not None else ""
        what = (f"loss term {name} became non-finite by {self.step_name} {self.step}" if deferred
                else f"loss term {name!r} is {value.detach().flatten()[0].item()} at {self.step_name} {self.step}")
        raise NonFiniteLossError(f"{type(self).__name__}: {what}{where}")

    def train_step(self) -> dict:
        """One :meth:`update`, then the counter, the CSV rows when due and :meth:`after_step`."""
        metrics = self.update()
        before = self.step
        self.step += self.steps_of(metrics)
        if crossed(before, self.step, self.log_every):
            self._check_deferred()
            if self.logger is not None and metrics:
                for name, value in self.log_metrics(metrics).items():
                    self.logger.log_scalar(name, value, self.step)
        self.after_step(metrics, before)
        return metrics

    def train(self, n: int | None = None, *, progress: bool = False, trace: bool = True):
        """Runs to the configured total (or ``n`` more steps, at most to the total).

        Checkpoints every ``checkpoint_every`` steps and at the end (when ``out_dir``).
        Returns the step metrics of this call as floats when ``trace`` (a host read per step:
        for tests and short runs; long runs pass ``trace=False``). The hook
        :meth:`on_train_end` may return something else, e.g. an online run's summary.
        """
        end = self.total if n is None else min(self.total, self.step + int(n))
        records: list | None = [] if trace else None
        bar = tqdm(total=self.total, initial=self.step, desc=self.exp_name, disable=not progress)
        try:
            self.on_train_start()
            while self.step < end:
                before = self.step
                record = self.train_step()
                if records is not None:
                    records.append(_host(record))
                bar.update(self.step - before)
                if self.out_dir is not None and crossed(before, self.step, self.checkpoint_every):
                    self.save_checkpoint()
        finally:
            bar.close()
        self._check_deferred()
        return self.on_train_end(records)

    # ---------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: config, step, learner state, RNG states."""
        return {"config": config_dict(self.config), "step": self.step, **self.learner_state(),
                "rng": rng_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict` into this (freshly built, same-config) learner.

        Raises ValueError naming the fields if the checkpoint's config differs (other than
        :attr:`RESUMABLE_CHANGES`).
        """
        if "config" in state:
            self._check_config(state["config"])
        self.step = int(state["step"])
        self.load_learner_state(state)
        set_rng_state(state["rng"])

    def _check_config(self, saved: dict[str, Any]) -> None:
        current = config_dict(self.config)
        saved = _plain(saved)
        # a field the checkpoint predates counts as its default (a dataclass config's)
        defaults = ({f.name: _plain(f.default) for f in dataclasses.fields(self.config)
                     if f.default is not dataclasses.MISSING}
                    if dataclasses.is_dataclass(self.config) else {})
        for k, v in defaults.items():
            saved.setdefault(k, v)
        diff = [f"{k}: checkpoint {saved.get(k)!r} != now {current[k]!r}" for k in current
                if k not in self.RESUMABLE_CHANGES and k in saved and saved.get(k) != current[k]]
        if diff:
            raise ValueError(f"{type(self).__name__}: the checkpoint was written with another config: "
                             + "; ".join(diff))

    def save_checkpoint(self, name: str = "checkpoint.pt") -> Path:
        """Writes ``<out_dir>/<name>`` atomically and flushes the CSV logs; returns the path."""
        if self.out_dir is None:
            raise RuntimeError(f"{type(self).__name__}.save_checkpoint: no out_dir configured")
        if not name.startswith("nonfinite"):
            self._check_deferred()  # never overwrite the last good checkpoint with non-finite weights
        flush_csv_logger(self.logger)
        return save_atomic(self.state_dict(), self.out_dir / name)

    def resume(self, path=None) -> bool:
        """Loads ``path`` (default ``<out_dir>/checkpoint.pt``) if it exists; returns whether it did.

        The checkpoint loads on this learner's device whatever device wrote it. CSV rows
        logged after the checkpoint's step (by a killed run) are dropped.
        """
        if path is None:
            if self.out_dir is None:
                raise RuntimeError(f"{type(self).__name__}.resume: no path and no out_dir")
            path = self.out_dir / "checkpoint.pt"
        path = Path(path)
        if not path.exists():
            return False
        self.load_state_dict(load_checkpoint(path))
        if self.logger is not None:
            close_csv_logger(self.logger)
            truncate_csv_logs(self.scalars_dir, self.step)
        return True
