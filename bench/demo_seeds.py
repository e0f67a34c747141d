"""How often does the demo's GVF-BCQ complete the rounded rectangle? (issue: the demo)

Trains GVF-BCQ with ``make demo``'s settings (``conf/pipeline.yaml``'s ``train_overrides``) for
each seed on one demo dataset, evaluates each policy on the demo's grid (rectangle_round,
0.4 m/s, CCW and CW, 90 s) and counts the runs that finish without an emergency stop.

    python -m gvfrl.pipeline out=outputs/demo          # once: the dataset (or any demo run's)
    python bench/demo_seeds.py --dataset outputs/demo/dataset --seeds 0-9 --out docs/results/demo_seeds

Writes ``<out>/demo_seeds.json`` (per seed and direction: completed, emergency stop time,
reward/s) and prints one JSON line per seed and a summary line. Seeds run ``--jobs`` at a time.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def demo_train_overrides() -> list[str]:
    import yaml
    return list(yaml.safe_load((ROOT / "conf" / "pipeline.yaml").read_text())["train_overrides"])


def run_seed(seed: int, dataset: Path, out: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    tdir, edir = out / f"seed{seed}" / "train", out / f"seed{seed}" / "eval"
    if not (tdir / "policy.pt").exists():
        subprocess.run([sys.executable, "-m", "gvfrl.train", "algo=gvf_bcq", f"dataset={dataset}", f"seed={seed}",
                        f"out_dir={tdir}", "progress=false", "device=cpu", f"hydra.run.dir={tdir}/hydra",
                        *demo_train_overrides()], check=True, env=env, capture_output=True, cwd=ROOT)
    if not (edir / "summary.csv").exists():
        subprocess.run([sys.executable, "-m", "gvfrl.evaluate", "policy=checkpoint", f"policy.path={tdir / 'policy.pt'}",
                        "policy.device=cpu", f"out_dir={edir}", "grid.roads=[rectangle_round]", "grid.max_speeds=[0.4]",
                        "grid.directions=[ccw,cw]", "duration_s=90", f"seed={seed}", "workers=1", "progress=false",
                        f"hydra.run.dir={edir}/hydra"], check=True, env=env, capture_output=True, cwd=ROOT)
    rows = list(csv.DictReader(open(edir / "summary.csv")))
    runs = []
    for r in rows:
        stopped = r["left_lane"] == "True"  # the emergency stop: the robot left the lane
        runs.append({"direction": r["direction"], "completed": not stopped,
                     "emergency_stop_s": float(r["stop_time_s"]) if stopped else None,
                     "reward_per_s": float(r["reward_per_s"]), "avg_abs_alpha": float(r["avg_abs_alpha"])})
    rec = {"seed": seed, "runs": runs, "both_completed": all(x["completed"] for x in runs)}
    print(json.dumps(rec), flush=True)
    return rec


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--seeds", default="0-9", help="a-b or a comma list")
    parser.add_argument("--out", default="outputs/demo_seeds")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    if "-" in args.seeds:
        a, b = args.seeds.split("-")
        seeds = list(range(int(a), int(b) + 1))
    else:
        seeds = [int(s) for s in args.seeds.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.jobs) as pool:
        recs = list(pool.map(lambda s: run_seed(s, Path(args.dataset).resolve(), out.resolve()), seeds))
    summary = {"seeds": len(recs), "both_directions_completed": sum(r["both_completed"] for r in recs),
               "runs_completed": sum(x["completed"] for r in recs for x in r["runs"]),
               "runs": sum(len(r["runs"]) for r in recs), "dataset": str(args.dataset),
               "train_overrides": demo_train_overrides(), "per_seed": recs}
    (out / "demo_seeds.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "per_seed"}), flush=True)


if __name__ == "__main__":
    main()
