"""``python -m gvfrl.readability dataset=<train dataset> eval_datasets=[<other roads>]``: can the
GVF targets be read from the predictor's inputs? (Hydra app.)

Trains the predictor's own network by plain supervised regression (no TD, no rho) of alpha_t,
beta_t and the data's discounted returns at each gamma, for a curve over data size, and
scores it per road on held-out rows of the training roads and on every row of the other
datasets (validation and test roads): the ceiling of what a GVF can read, and the tool the
simulator's choices are made with (docs/evaluation.md, "Can the predictions be read?").
Config: ``conf/readability.yaml`` (schema
:class:`gvfrl.evaluation.readability_config.ReadabilityConfig`).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from gvfrl.evaluation.readability_config import register_readability_config

register_readability_config()


def summary_lines(summary: dict) -> list[str]:
    """One line per model, fraction and scope: the correlation of every target."""
    pooled = summary["pooled"]
    keys = list(dict.fromkeys((ln["model"], ln["fraction"], ln["scope"]) for ln in pooled))
    out = []
    for model, frac, scope in keys:
        cells = [f"{ln['target']} {'-' if ln['corr'] is None else format(ln['corr'], '.2f')}"
                 for ln in pooled if (ln["model"], ln["fraction"], ln["scope"]) == (model, frac, scope)]
        out.append(f"{model:10s} {frac:<5g} {scope:13s} corr: " + "  ".join(cells))
    return out


@hydra.main(version_base="1.3", config_path="../conf", config_name="readability")
def main(cfg: DictConfig) -> None:
    """Run the readability instrument; write CSV, JSON and PNG."""
    from gvfrl.evaluation.readability_run import run_readability

    if cfg.out_dir:
        out = str(cfg.out_dir)
    else:
        from hydra.core.hydra_config import HydraConfig
        out = HydraConfig.get().runtime.output_dir
    try:
        summary = run_readability(cfg, out)
    except (FileNotFoundError, KeyError, ValueError) as err:
        raise SystemExit(f"gvfrl.readability: error: {err}") from None
    for line in summary_lines(summary):
        print(line)
    print(f"gvfrl.readability: {summary['rows']['train']} training rows, {summary['seconds']} s; outputs in {out}")


if __name__ == "__main__":
    main()
