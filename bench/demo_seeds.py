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


DEMO_GRID = ["grid.roads=[rectangle_round]", "grid.max_speeds=[0.4]", "grid.directions=[ccw,cw]", "duration_s=90"]


def _run(args: list[str], log: Path) -> None:
    """Run ``python -m <args>`` single-threaded; on failure, raise with the log's tail."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as f:
        rc = subprocess.run([sys.executable, "-m", *args], env=env, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode
    if rc:
        raise RuntimeError(f"python -m {' '.join(args[:2])} failed (rc {rc}); its log: {log}\n"
                           + "".join(open(log).readlines()[-20:]))


def train_seed(seed: int, dataset: Path, tdir: Path, extra: list[str] = ()) -> Path:
    """GVF-BCQ with the demo's train overrides (plus ``extra``) into ``tdir``; kept if done."""
    if not (tdir / "policy.pt").exists():
        _run(["gvfrl.train", "algo=gvf_bcq", f"dataset={dataset}", f"seed={seed}", f"out_dir={tdir}",
              "progress=false", "device=cpu", f"hydra.run.dir={tdir}/hydra", *demo_train_overrides(), *extra],
             tdir.parent / f"{tdir.name}.log")
    return tdir / "policy.pt"


def evaluate_policy(policy: Path, edir: Path, seed: int, grid: list[str] = DEMO_GRID) -> list[dict]:
    """Closed-loop runs of ``policy`` on ``grid`` into ``edir``; one dict per run."""
    if not (edir / "summary.csv").exists():
        _run(["gvfrl.evaluate", "policy=checkpoint", f"policy.path={policy}", "policy.device=cpu", f"out_dir={edir}",
              *grid, f"seed={seed}", "workers=1", "progress=false", f"hydra.run.dir={edir}/hydra"],
             edir.parent / f"{edir.name}.log")
    runs = []
    for r in csv.DictReader(open(edir / "summary.csv")):
        stopped = r["left_lane"] == "True"  # the emergency stop: the robot left the lane
        runs.append({"road": r["road"], "max_speed": float(r["max_speed"]), "direction": r["direction"],
                     "completed": not stopped, "emergency_stop_s": float(r["stop_time_s"]) if stopped else None,
                     "reward_per_s": float(r["reward_per_s"]), "avg_abs_alpha": float(r["avg_abs_alpha"]),
                     "near_out_of_lane": float(r["near_out_of_lane"])})
    return runs


def run_seed(seed: int, dataset: Path, out: Path, extra: list[str] = ()) -> dict:
    tdir, edir = out / f"seed{seed}" / "train", out / f"seed{seed}" / "eval"
    runs = evaluate_policy(train_seed(seed, dataset, tdir, extra), edir, seed)
    rec = {"seed": seed, "runs": runs, "both_completed": all(x["completed"] for x in runs)}
    print(json.dumps(rec), flush=True)
    return rec


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--seeds", default="0-9", help="a-b or a comma list")
    parser.add_argument("--out", default="outputs/demo_seeds")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--extra", nargs="*", default=[],
                        help="train overrides after the demo's, e.g. 'algo.gvf.augment=[flip,shift]'")
    args = parser.parse_args()
    if "-" in args.seeds:
        a, b = args.seeds.split("-")
        seeds = list(range(int(a), int(b) + 1))
    else:
        seeds = [int(s) for s in args.seeds.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.jobs) as pool:
        recs = list(pool.map(lambda s: run_seed(s, Path(args.dataset).resolve(), out.resolve(), args.extra), seeds))
    summary = {"seeds": len(recs), "both_directions_completed": sum(r["both_completed"] for r in recs),
               "runs_completed": sum(x["completed"] for r in recs for x in r["runs"]),
               "runs": sum(len(r["runs"]) for r in recs), "dataset": str(args.dataset),
               "train_overrides": demo_train_overrides() + list(args.extra), "per_seed": recs}
    (out / "demo_seeds.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "per_seed"}), flush=True)


if __name__ == "__main__":
    main()
