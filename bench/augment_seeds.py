"""Do image augmentations make the GVF predictions generalize to unseen roads? (issue 17)

For each augmentation variant and seed, trains the demo's GVF-BCQ (``conf/pipeline.yaml``'s
``train_overrides``, plus ``algo.gvf.augment=<variant>``) on one demo dataset, checks the
predictor against the simulator's Monte Carlo truth (``python -m gvfrl.evaluate_predictions``)
and drives the policy on the demo grid and on the test grid (3 test roads + 3 damaged, 0.4 and
0.25 m/s, CCW and CW). Every stage is kept once done, so an interrupted study resumes.

    python -m gvfrl.pipeline out=outputs/demo        # once: the dataset (or any demo run's)
    python bench/augment_seeds.py --dataset outputs/demo/dataset --seeds 0-2 --out outputs/augment_seeds
    python bench/augment_seeds.py --report --out outputs/augment_seeds --report-dir docs/results/augment_seeds

``--report`` aggregates whatever has finished: per variant, road group and prediction the mean
MAE and correlation over seeds with a 95% t-interval, and the paired difference to flip only
(same seed, same data); closed-loop stops and reward per second per variant.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from demo_seeds import DEMO_GRID, _run, evaluate_policy, train_seed  # noqa: E402

VARIANTS = {"flip": ["flip"], "flip_shift": ["flip", "shift"], "flip_photometric": ["flip", "photometric"],
            "flip_shift_photometric": ["flip", "shift", "photometric"]}
TEST_GRID = ["grid.roads=[rectangle_round,oval,complex,rectangle_round-D,oval-D,complex-D]",
             "grid.max_speeds=[0.4,0.25]", "grid.directions=[ccw,cw]", "duration_s=300"]
# road groups of the prediction check; the demo dataset drives circle, kidney and serpent
GROUPS = {"seen roads": ["circle", "kidney", "serpent"], "unseen training roads": ["figure8", "rectangle", "triangle"],
          "test roads": ["rectangle_round", "oval", "complex"], "damaged test roads": ["rectangle_round-D", "oval-D", "complex-D"]}


def extra_overrides(variant: str) -> list[str]:
    """The variant's augmentations, after the demo's overrides (which now hold the demo's own),
    and the one push per update the study ran with (the demo now reads its data 1.7 times)."""
    return [f"algo.gvf.augment=[{','.join(VARIANTS[variant])}]", "algo.gvf.data_passes=0"]


def check_predictions(tdir: Path, pdir: Path) -> Path:
    if not (pdir / "metrics.csv").exists():
        _run(["gvfrl.evaluate_predictions", f"predictor={tdir / 'predictor.pt'}", f"out_dir={pdir}", "plots=false",
              "progress=false", f"hydra.run.dir={pdir}/hydra"], pdir.parent / f"{pdir.name}.log")
    return pdir / "metrics.csv"


def run_one(variant: str, seed: int, dataset: Path, out: Path, stages: set[str]) -> None:
    sdir = out / variant / f"seed{seed}"
    policy = train_seed(seed, dataset, sdir / "train", extra_overrides(variant))
    if "predictions" in stages:
        check_predictions(sdir / "train", sdir / "predictions")
    if "demo" in stages:
        evaluate_policy(policy, sdir / "eval_demo", seed, DEMO_GRID)
    if "test" in stages:
        evaluate_policy(policy, sdir / "eval_test", seed, TEST_GRID)
    print(json.dumps({"variant": variant, "seed": seed, "stages": sorted(stages), "done": True}), flush=True)


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset")
    parser.add_argument("--seeds", default="0-2")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--stages", default="predictions,demo,test", help="after training: predictions,demo,test")
    parser.add_argument("--out", default="outputs/augment_seeds")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--report", action="store_true", help="aggregate the finished runs instead")
    parser.add_argument("--report-dir", default=None)
    args = parser.parse_args()
    out = Path(args.out).resolve()
    if args.report:
        from augment_report import write_report
        write_report(out, Path(args.report_dir or out / "report"), list(VARIANTS), GROUPS)
        return
    if not args.dataset:
        parser.error("--dataset is required (a demo dataset: python -m gvfrl.pipeline out=outputs/demo)")
    variants = args.variants.split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        parser.error(f"--variants: unknown {unknown} (known: {list(VARIANTS)})")
    stages = set(args.stages.split(",")) - {""}
    jobs = [(v, s) for s in _seeds(args.seeds) for v in variants]
    with ThreadPoolExecutor(args.jobs) as pool:
        list(pool.map(lambda vs: run_one(vs[0], vs[1], Path(args.dataset).resolve(), out, stages), jobs))


if __name__ == "__main__":
    main()
