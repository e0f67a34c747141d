"""The training engine every learner runs on: one run loop, one checkpoint/resume, one seeding.

* :class:`RunLoop` (``loop.py``): the loop itself (progress bar, CSV logging every
  ``log_every`` steps, checkpoints every ``checkpoint_every`` steps, the NaN stop, exact resume
  with a config check). A learner subclasses it and supplies ``update()`` (one unit of work ->
  metrics as tensors), its state and its data source.
* ``checkpoint.py``: atomic saves, RNG snapshots (python, numpy, torch, CUDA), CSV log
  truncation on resume.
* ``device.py``: ``device: auto | cpu | cuda | cuda:N`` and the ``compile`` / ``cudagraphs``
  wrappers of an update step.
* ``optim.py``: the Adam every learner uses.
"""

from .checkpoint import rng_state, save_atomic, seed_everything, set_rng_state, truncate_csv_logs
from .device import compile_step, generator_state, resolve_device, restore_generator
from .loop import NonFiniteLossError, RunLoop
from .optim import make_adam

__all__ = ["RunLoop", "NonFiniteLossError", "make_adam", "rng_state", "set_rng_state", "seed_everything",
           "save_atomic", "truncate_csv_logs", "resolve_device", "compile_step", "generator_state",
           "restore_generator"]
