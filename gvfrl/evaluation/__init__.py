"""Closed-loop evaluation of driving policies in the Jackal simulator (appendix, Test Results).

* :mod:`.metrics`: the paper's metrics of one run (reward per second, jerks, ...).
* :mod:`.policies`: the :class:`DrivingPolicy` protocol, adapters and :func:`make_policy`.
* :mod:`.runner`: one run / a grid of runs (parallel, reproducible under a seed).
* :mod:`.outputs`, :mod:`.tables`, :mod:`.plots`: CSVs, Markdown tables, PNG figures.
* :mod:`.curves`, :mod:`.torcs_plots`, :mod:`.figures`: training curves, multirun and TORCS
  sweep figures (Figs. 23-28) of the plot app, and their shared layout.
* :mod:`.config`: the Hydra schemas of ``python -m gvfrl.evaluate``.

See docs/evaluation.md.
"""

from .metrics import NEAR_OUT_OF_LANE, RunMetrics, run_metrics
from .policies import (DrivingPolicy, LocalizationNoise, MPCPolicy, PurePursuitPolicy,
                       TensorDictPolicy, make_policy, register_policy)
from .runner import RunResult, RunSpec, make_grid, run_grid, run_one

__all__ = ["NEAR_OUT_OF_LANE", "RunMetrics", "run_metrics", "DrivingPolicy",
           "LocalizationNoise", "MPCPolicy", "PurePursuitPolicy", "TensorDictPolicy",
           "make_policy", "register_policy", "RunResult", "RunSpec", "make_grid", "run_grid",
           "run_one", "evaluate"]


def evaluate(cfg, out_dir):
    """Run the grid of ``cfg`` and write every output to ``out_dir``; return summary rows."""
    from .report import evaluate as _evaluate
    return _evaluate(cfg, out_dir)
