"""What ``algo.gvf.data_passes`` costs: GVF training steps per second of the demo's GVF
(``conf/pipeline.yaml``'s ``train_overrides``) with ``data_passes=1.7`` (the demo's and
``+experiment=results``' setting: 2.6 transitions pushed per update at the demo's sizes, each
push computing rho with the discriminator) against ``data_passes=0`` (the paper's one push per
update), on one dataset, the same number of steps, one after the other (alternating order
over ``--repeats``; the fastest of each kept). Prints one JSON line per figure.

    python bench/bench_data_passes.py [--dataset outputs/demo/dataset] [--steps 600] [--repeats 2]

Without ``--dataset``, a synthetic dataset of the demo's size (3,352 rows of 1x60x120, 12 bags)
in a temporary folder: the speed depends on the sizes, not on the images.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch
import yaml

ROOT = Path(__file__).resolve().parents[1]


def demo_gvf_config(data_passes: float):
    """The demo's GVFTrainConfig (its train overrides on ``algo=gvf_bcq``) with ``data_passes``."""
    from hydra import compose, initialize_config_dir

    from gvfrl.agents.offline_config import gvf_train_config
    from gvfrl.train import register_configs
    overrides = [o for o in yaml.safe_load((ROOT / "conf" / "pipeline.yaml").read_text())["train_overrides"]
                 if not o.startswith("algo.gvf.data_passes=")]
    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["algo=gvf_bcq", "dataset=unused", *overrides])
    gcfg = gvf_train_config(cfg.algo.gvf, 0)
    return dataclasses.replace(gcfg, data_passes=data_passes, checkpoint_every=0)


def steps_per_s(dataset, data_passes: float, steps: int) -> tuple[float, float]:
    """(steps/s over ``steps`` GVF steps after the warm-up fill, the run's push rate)."""
    from gvfrl.gvf import GVFTrainer
    cfg = demo_gvf_config(data_passes)
    cfg = dataclasses.replace(cfg, image_hw=tuple(int(v) for v in dataset.get("pixels").shape[-2:]))
    trainer = GVFTrainer.offline(cfg, dataset)
    trainer.train_step()  # the warm-up fill and first-call costs
    t0 = time.perf_counter()
    for _ in range(steps):
        trainer.train_step()
    return steps / (time.perf_counter() - t0), trainer.push_rate


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset", help="a processed dataset folder (default: a synthetic one of the demo's size)")
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    import tempfile
    tmp = tempfile.TemporaryDirectory()
    if args.dataset:
        from gvfrl.data.dataset import open_dataset
        dataset, _ = open_dataset(args.dataset)
    else:
        from gvfrl.data.synthetic import make_synthetic_dataset
        dataset = make_synthetic_dataset(3352, 60, 120, n_bags=12, seed=0, path=Path(tmp.name) / "data")
    best = {0.0: 0.0, 1.7: 0.0}
    rates = {}
    for r in range(args.repeats):
        for passes in ((0.0, 1.7) if r % 2 == 0 else (1.7, 0.0)):
            value, rates[passes] = steps_per_s(dataset, passes, args.steps)
            best[passes] = max(best[passes], value)
    print(json.dumps({"name": "gvf_demo_steps_per_s_data_passes_1.7", "value": round(best[1.7], 2),
                      "unit": "steps/s", "baseline": round(best[0.0], 2), "ratio": round(best[1.7] / best[0.0], 3),
                      "push_rate": round(rates[1.7], 3), "baseline_push_rate": rates[0.0],
                      "dataset_rows": int(dataset.shape[0]), "dataset": args.dataset or "synthetic",
                      "steps": args.steps, "threads": args.threads}))
    tmp.cleanup()


if __name__ == "__main__":
    main()
