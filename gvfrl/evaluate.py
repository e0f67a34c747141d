"""``python -m gvfrl.evaluate``: closed-loop evaluation of a driving policy (Hydra app).

Config: ``conf/evaluate.yaml`` (schema :class:`gvfrl.evaluation.config.EvaluateConfig`) with
the ``env`` group (``conf/env/jackal.yaml``) and the ``policy`` group (``conf/policy/``:
pure_pursuit, mpc, checkpoint). See ``docs/evaluation.md``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from gvfrl.evaluation.config import register_eval_configs

register_eval_configs()


def _output_dir(cfg: DictConfig) -> str:
    if cfg.out_dir:
        return str(cfg.out_dir)
    from hydra.core.hydra_config import HydraConfig
    return HydraConfig.get().runtime.output_dir


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    """Evaluate ``cfg.policy`` over ``cfg.grid``; write CSVs, tables.md and PNGs."""
    from gvfrl.evaluation.report import evaluate

    out = _output_dir(cfg)
    try:
        rows = evaluate(cfg, out)
    except (FileNotFoundError, ImportError, KeyError, TypeError, ValueError) as err:
        raise SystemExit(f"gvfrl.evaluate: error: {err}") from None
    stops = sum(bool(r["left_lane"]) for r in rows)
    print(f"gvfrl.evaluate: {len(rows)} runs, {stops} emergency stops; outputs in {out}")


if __name__ == "__main__":
    main()
