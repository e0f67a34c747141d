"""Which part of a TORCS-like track's look breaks a GVF-DDPG predictor? (issue 27)

Rollouts of the readability instrument's noisy driver (gvfrl.evaluation.torcs_rollouts) on a
test track and on variants of its world file with one visual element removed at a time (the
dashed centre line, then the kerbs, then the concrete surface replaced by asphalt), scored
against a GVF-DDPG ``predictor.pt`` (Pearson correlation of each prediction with the rollouts'
discounted return). One JSON line per variant.

    python bench/torcs_track_variants.py --predictor outputs/torcs_long/gvf_ddpg/seed0/predictor.pt
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import torch
import yaml


def variants(spec: dict) -> dict[str, dict]:
    """The track and its variants, each removing one more element than the last."""
    out = {spec["name"]: spec}
    marking = dict(spec.get("marking", {}))
    steps = [("nocentre", lambda s, m: m.pop("dashed_center", None)),
             ("nokerb", lambda s, m: m.pop("curbs", None)),
             ("asphalt", lambda s, m: s.__setitem__("surface", "asphalt"))]
    cur, name = dict(spec), spec["name"]
    for tag, change in steps:
        cur, marking = dict(cur), dict(marking)
        change(cur, marking)
        cur["marking"] = marking
        name = f"{name}-{tag}"
        cur["name"] = name
        out[name] = cur
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--predictor", required=True)
    p.add_argument("--track", default="wheel-2")
    p.add_argument("--frames", type=int, default=2000)
    p.add_argument("--seed", type=int, default=1005)
    args = p.parse_args()
    torch.set_num_threads(1)
    from gvfrl.envs import TorcsLikeEnv
    from gvfrl.evaluation.predictions import load_predictor, predict
    from gvfrl.evaluation.readability import readability_targets, score
    from gvfrl.evaluation.torcs_rollouts import DriverConfig, drive, make_driver
    from gvfrl.sim.worlds import ENVS_DIR
    pred = load_predictor(args.predictor)
    spec = yaml.safe_load((Path(ENVS_DIR) / "torcs" / f"{args.track}.yaml").read_text())
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "torcs").mkdir()
        for name, s in variants(spec).items():
            (Path(tmp) / "torcs" / f"{name}.yaml").write_text(yaml.safe_dump(s, sort_keys=False))
            env = TorcsLikeEnv(roads=[name], road_sampling="cycle", random_start=True, max_steps=1200, envs_dir=tmp)
            rows = drive(env, make_driver(env, DriverConfig(), np.random.default_rng(args.seed)), args.frames,
                         args.seed, name)
            y, v, names = readability_targets(rows["alpha"], rows["beta"], rows["done"], pred.gammas)
            phi = predict(pred, {"pixels": rows["pixels"], "speed": rows["speed"].astype(np.float32)[:, None],
                                 "last_action": rows["last_action"].astype(np.float32)})
            corr = {}
            for k, n in enumerate(pred.names()):
                j = names.index(n)
                c = score(phi[v[:, j], k], y[v[:, j], j])["corr"]
                corr[n] = None if c is None else round(c, 3)
            print(json.dumps({"name": f"gvf_corr_{name}", "track": name, "surface": s["surface"],
                              "marking": s.get("marking", {}), "frames": args.frames, "corr": corr,
                              "predictor": str(args.predictor)}), flush=True)


if __name__ == "__main__":
    main()
