"""Per road of a processed dataset with ``beta_ahead``: the share of rows at a sharp bend that
turns with the bag's loop direction and against it, and the mean |beta|, |beta_ahead| (rad).

A row's bend is ``beta_ahead - beta`` (rad): how far the road ``beta_ahead_m`` ahead has turned
from the road at the robot, positive to the left. A bag driven forward (the waypoint order,
counter-clockwise on the project's roads) turns left with its loop; one driven in reverse turns
right with it. One JSON line per road, and one for the whole dataset (the mean over its roads).

    python bench/corner_directions.py outputs/myopic_val2/dataset [data/val2 ...] [--sharp 0.5]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--sharp", type=float, default=0.5, help="a bend sharper than this (rad) counts")
    args = ap.parse_args()
    from gvfrl.data.dataset import open_dataset
    for path in args.datasets:
        td, meta = open_dataset(path)
        if "beta_ahead" not in td.keys():
            raise SystemExit(f"{path}: no beta_ahead (python -m gvfrl.process out={path} relabel=true beta_ahead_m=0.5)")
        ahead, beta = td["beta_ahead"].numpy().astype(np.float64), td["beta"].numpy().astype(np.float64)
        bend = ahead - beta
        bag = td["bag_id"].numpy()
        per_road: dict[str, list] = {}
        for b in meta["bags"]:
            loop = 1.0 if b["direction"] == "forward" else -1.0
            m = bag == b["bag_id"]
            per_road.setdefault(b["road"], []).append((loop * bend[m], beta[m], ahead[m]))
        rows = []
        for road, parts in per_road.items():
            t = np.concatenate([p[0] for p in parts])
            rows.append({"name": "corner_directions", "dataset": path, "road": road, "rows": int(len(t)),
                         "mean_abs_beta": round(float(np.abs(np.concatenate([p[1] for p in parts])).mean()), 4),
                         "mean_abs_beta_ahead": round(float(np.abs(np.concatenate([p[2] for p in parts])).mean()), 4),
                         "with_loop": round(float(np.mean(t > args.sharp)), 4),
                         "against_loop": round(float(np.mean(t < -args.sharp)), 4),
                         "sharp_rad": args.sharp, "beta_ahead_m": meta.get("config", {}).get("beta_ahead_m")})
            print(json.dumps(rows[-1]))
        print(json.dumps({"name": "corner_directions", "dataset": path, "road": "mean over roads",
                          "with_loop": round(float(np.mean([r["with_loop"] for r in rows])), 4),
                          "against_loop": round(float(np.mean([r["against_loop"] for r in rows])), 4),
                          "sharp_rad": args.sharp}))


if __name__ == "__main__":
    main()
