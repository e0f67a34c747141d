"""What the random walk drives: heading, offset and steering statistics of collected bags.

Reads the simulator's truth (``<bag>.truth.npz``, written by ``python -m gvfrl.collect``) of
every bag in each folder and prints one JSON line per folder: the spread of beta (rad), its
median and 90th percentile, the share of steps with |beta| > 1 rad (the robot facing across
the lane) and > 0.5 rad, the spread and 95th percentile of |alpha| (the lateral exploration)
and the share of steps with |steer| > 1 rad (turning nearly on the spot). (issue 26)

    python -m gvfrl.collect out=data/rw_a roads=[hexagon,lshape,peanut] seconds_per_bag=60 \\
        test_carpet_fraction=0 seed=7 controller.skip_angle=1.0
    python bench/random_walk_stats.py data/rw_a [data/rw_b ...]
"""

from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np


def stats(folder) -> dict:
    files = sorted(glob.glob(str(Path(folder) / "*.truth.npz")))
    if not files:
        raise SystemExit(f"random_walk_stats: no <bag>.truth.npz in {folder} (collect with truth=true)")
    z = [np.load(f) for f in files]
    beta = np.concatenate([d["beta"] for d in z])
    alpha = np.concatenate([d["alpha"] for d in z])
    steer = np.concatenate([d["steer"] for d in z])
    r = lambda v: round(float(v), 4)  # noqa: E731
    return {"folder": str(folder), "bags": len(files), "steps": int(len(beta)),
            "beta_std": r(beta.std()), "beta_abs_p50": r(np.percentile(np.abs(beta), 50)),
            "beta_abs_p90": r(np.percentile(np.abs(beta), 90)),
            "share_beta_gt_1": r(np.mean(np.abs(beta) > 1.0)), "share_beta_gt_0.5": r(np.mean(np.abs(beta) > 0.5)),
            "alpha_std": r(alpha.std()), "alpha_abs_p95": r(np.percentile(np.abs(alpha), 95)),
            "share_steer_gt_1": r(np.mean(np.abs(steer) > 1.0))}


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    for folder in sys.argv[1:]:
        print(json.dumps(stats(folder)))
