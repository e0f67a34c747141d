"""``python -m gvfrl.evaluate_predictions predictor=<predictor.pt | policy.pt>``: are the
learned GVF predictions right? (Hydra app.)

Samples states along laps of the training and test roads (intact and damaged), computes
their true GVFs by Monte Carlo rollouts of the target policy tau in the simulator and compares
the predictor's phi with them per prediction (MAE, correlation). Config:
``conf/evaluate_predictions.yaml`` (schema
:class:`gvfrl.evaluation.prediction_config.EvaluatePredictionsConfig`); see
docs/evaluation.md, "Are the predictions right?".
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from gvfrl.evaluation.prediction_config import register_prediction_configs

register_prediction_configs()


def _output_dir(cfg: DictConfig) -> str:
    if cfg.out_dir:
        return str(cfg.out_dir)
    from hydra.core.hydra_config import HydraConfig
    return HydraConfig.get().runtime.output_dir


def summary_lines(result: dict) -> list[str]:
    """One line per road group: MAE and correlation of every prediction."""
    lines = []
    for scope in ("train", "test", "test-D"):
        per = result["scopes"].get(scope)
        if per is None:
            continue
        cells = [f"{n} {m['mae']:.3f}/{'-' if m['corr'] is None else format(m['corr'], '.2f')}"
                 for n, m in per.items()]
        lines.append(f"{scope:7s} (MAE/corr) " + "  ".join(cells))
    return lines


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate_predictions")
def main(cfg: DictConfig) -> None:
    """Compare ``cfg.predictor`` with the Monte Carlo truth; write CSV, JSON and PNGs."""
    from gvfrl.evaluation.predictions import evaluate_predictions

    out = _output_dir(cfg)
    try:
        result = evaluate_predictions(cfg, out)
    except (FileNotFoundError, KeyError, TypeError, ValueError) as err:
        raise SystemExit(f"gvfrl.evaluate_predictions: error: {err}") from None
    for line in summary_lines(result):
        print(line)
    print(f"gvfrl.evaluate_predictions: {result['n_states']} states, "
          f"{result['n_rollouts']} rollouts each, horizon {result['horizon_steps']} steps; "
          f"outputs in {out}")


if __name__ == "__main__":
    main()
