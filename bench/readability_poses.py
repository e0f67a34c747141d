"""Can alpha_t and beta_t be read from one image at independently drawn poses? (issue 26)

The readability instrument's regressor (:func:`gvfrl.evaluation.readability.fit_regressor`)
trained on policy images rendered directly by ``JackalLaneEnv`` at poses drawn uniformly along
the six training roads (offset +-0.3 m, heading +-0.4 rad from the road, both directions, each
road's own carpet), scored on poses drawn the same way on the three validation roads (the test
carpet) and on fresh poses of the training roads. No random walk, no bags: the camera's share
of the problem alone. One JSON line per camera variant.

    python bench/readability_poses.py                                  # the default camera
    python bench/readability_poses.py --camera '{"f": 500.0}' --per-road 1000 --steps 4000

Choices: the image effects and the room as in the simulator's defaults; ``--light`` network
(the results' GVF); 2,000 Adam updates of batch 64 by default.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch

TRAIN = ["circle", "rectangle", "triangle", "kidney", "serpent", "figure8"]
VALIDATION = ["hexagon", "lshape", "peanut"]


def render_poses(roads, camera, n_per: int, seed: int, offset: float = 0.3, heading: float = 0.4):
    """ReadabilityData of ``n_per`` poses per road and direction (targets alpha_t, beta_t)."""
    from gvfrl.envs.jackal import JackalLaneEnv
    from gvfrl.evaluation.readability import ReadabilityData, readability_targets
    rng = np.random.default_rng(seed)
    pix, alpha, beta, names = [], [], [], []
    for road in roads:
        for direction in ("ccw", "cw"):
            env = JackalLaneEnv(road=road, direction=direction, camera=camera)
            env.reset(seed=seed)
            for _ in range(n_per):
                s = rng.uniform(0, env.sim.road.length)
                lab = env.sim.reset(env.np_random, s, rng.uniform(-offset, offset),
                                    rng.uniform(-heading, heading), 0.0)
                pix.append(env.sim.render_policy()[None])
                alpha.append(lab.alpha)
                beta.append(lab.beta)
                names.append(road)
    n = len(alpha)
    y, v, _ = readability_targets(np.array(alpha), np.array(beta), np.ones(n, bool), [], tol=0.5)
    return ReadabilityData(torch.from_numpy(np.stack(pix)), torch.zeros(n, 1), torch.zeros(n, 2),
                           torch.from_numpy(y), torch.from_numpy(v), np.array(names, dtype=object),
                           np.zeros(n, np.int64))


def main() -> None:
    from gvfrl.evaluation.readability import fit_regressor, predict_targets, score
    from gvfrl.sim.camera import JACKAL_CAMERA
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--camera", default="{}", help="JSON of CameraModel fields to change, e.g. '{\"f\": 500.0}'")
    ap.add_argument("--per-road", type=int, default=250, help="training poses per road and direction")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--paper-sized", action="store_true", help="the paper-sized extractor instead of the light one")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    variant = json.loads(args.camera)
    camera = dataclasses.replace(JACKAL_CAMERA, **variant)
    t0 = time.time()
    train = render_poses(TRAIN, camera, args.per_road, args.seed)
    fresh = render_poses(TRAIN, camera, 40, args.seed + 5)
    val = render_poses(VALIDATION, camera, 150, args.seed + 1)
    net, mean, std = fit_regressor(train, np.arange(len(train)), steps=args.steps, batch_size=64, lr=3e-4,
                                   light=not args.paper_sized, flip=True, seed=args.seed)
    out = {"camera": variant, "per_road": args.per_road, "steps": args.steps, "light": not args.paper_sized}
    for scope, data in (("train_fresh", fresh), ("validation", val)):
        pred = predict_targets(net, mean, std, data, np.arange(len(data)))
        for j, name in enumerate(("alpha_t", "beta_t")):
            s = score(pred[:, j], data.targets[:, j].numpy())
            out[f"{scope}_{name}_corr"] = round(s["corr"], 3)
            out[f"{scope}_{name}_mae"] = round(s["mae"], 3)
    out["seconds"] = round(time.time() - t0, 1)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
