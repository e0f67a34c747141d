"""Replay one evaluation run of a GVF-BCQ policy and record its predictions beside their truth.

The run is driven again exactly as ``python -m gvfrl.evaluate`` drove it (the same env, seed
and policy, so the same trajectory; the script checks the first steps against the run's
trace CSV when given one), and at every step the policy's own predictor is read on the frames
the policy saw: ``<cumulant>@0`` for each cumulant against its value at the next step (alpha,
beta, beta_ahead at ``--ahead`` m). One JSON line per run (the correlations over the run and
over its last ``--tail-s`` seconds before a stop), and a CSV of the steps with ``--csv``.

    python bench/run_predictions.py --policy outputs/<run>/train/seed0/policy.pt \
        --road stairs --direction cw --speed 0.4 --experiment results_frames \
        [--trace outputs/<run>/eval/gvf_bcq/seed0/runs/GVF-BCQ-0.4-CW__stairs.csv] [--csv out.csv]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

CONF = Path(__file__).resolve().parents[1] / "conf"


def _eval_config(args):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import gvfrl.evaluate  # noqa: F401 - registers the structured schemas
    import gvfrl.pipeline  # noqa: F401
    with initialize_config_dir(str(CONF), version_base="1.3"):
        pcfg = compose("pipeline", overrides=[f"+experiment={args.experiment}"] if args.experiment else [])
        c = compose("evaluate", overrides=["policy=checkpoint"])
    values = {"policy.label": "GVF-BCQ", "policy.path": args.policy, "seed": args.seed, "duration_s": args.seconds,
              **{f"env.camera.{k}": v for k, v in OmegaConf.to_container(pcfg.camera).items()}}
    for key, value in values.items():
        OmegaConf.update(c, key, value, merge=False)
    return c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", required=True)
    ap.add_argument("--road", required=True)
    ap.add_argument("--direction", default="ccw")
    ap.add_argument("--speed", type=float, default=0.4)
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=0, help="the evaluation's seed (the training seed in the pipeline)")
    ap.add_argument("--experiment", default="results_frames")
    ap.add_argument("--ahead", type=float, default=None,
                    help="beta_ahead's distance (m) of the truth; default: the predictor's own")
    ap.add_argument("--tail-s", type=float, default=3.0)
    ap.add_argument("--trace", default=None)
    ap.add_argument("--csv", default=None)
    args = ap.parse_args()

    import torch

    from gvfrl.bags.labels import beta_ahead
    from gvfrl.config import make_env_from_config
    from gvfrl.data.frames import FrameStack
    from gvfrl.evaluation.policies import make_policy
    from gvfrl.evaluation.predictions import load_predictor, predict
    from gvfrl.evaluation.runner import RunSpec, _clip_action, run_seed

    torch.set_num_threads(1)
    cfg = _eval_config(args)
    spec = RunSpec("GVF-BCQ", args.road, args.direction, args.speed, args.seconds)
    seed = run_seed(cfg.seed, spec.name)
    env = make_env_from_config(cfg.env, road=spec.road, direction=spec.direction, max_speed=spec.max_speed,
                               time_limit=spec.duration_s)
    policy = make_policy(cfg, env, seed=seed + 1)
    pred = load_predictor(args.policy)
    names = pred.names()
    ahead = args.ahead if args.ahead is not None else (pred.beta_ahead_m or 0.5)
    zero = {c: names.index(f"{c}@0") for c in pred.cumulants}
    obs, info = env.reset(seed=seed)
    policy.reset(env)
    frames = FrameStack(pred.frame_lags)
    road = env.unwrapped.sim.road
    rows, left = [], False
    for k in range(int(round(spec.duration_s / env.dt))):
        stacked = frames.push(obs["pixels"])
        phi = predict(pred, {"pixels": stacked[None], "speed": np.asarray(obs["speed"])[None],
                             "last_action": np.asarray(obs["last_action"])[None]})[0]
        cmd = np.asarray(policy.act(obs, info), np.float64).reshape(-1)
        obs, _, terminated, _, info = env.step(_clip_action(cmd, spec.max_speed, spec.name))
        yaw = float(info["pose"][2])
        truth = {"alpha": info["alpha"], "beta": info["beta"],
                 "beta_ahead": float(beta_ahead(road, [info["s"]], [yaw], ahead)[0])}
        rows.append({"t": (k + 1) * env.dt, "steer": cmd[0], **{f"{c}_true": truth[c] for c in truth},
                     **{f"{c}@0": float(phi[j]) for c, j in zero.items()}})
        if terminated:
            left = True
            break
    if args.trace:
        with open(args.trace) as f:
            ref = list(csv.DictReader(f))
        n = min(len(ref), len(rows))
        d = max(abs(float(ref[i]["alpha"]) - rows[i]["alpha_true"]) for i in range(n))
        if d > 1e-5 or len(ref) != len(rows):
            print(json.dumps({"warning": f"replay differs from {args.trace}: max |alpha| diff {d:.2e}, "
                                         f"{len(rows)} vs {len(ref)} steps"}))
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    t = np.array([r["t"] for r in rows])
    out = {"name": "run_predictions", "run": spec.name, "policy": args.policy, "steps": len(rows),
           "left_lane": left, "stop_time_s": float(t[-1]) if left else None}
    for c in zero:
        p = np.array([r[f"{c}@0"] for r in rows])
        y = np.array([r[f"{c}_true"] for r in rows])
        tail = t >= t[-1] - args.tail_s
        out[c] = {"corr": float(np.corrcoef(p, y)[0, 1]) if p.std() > 0 and y.std() > 0 else None,
                  "mae": float(np.abs(p - y).mean()),
                  f"last_{args.tail_s:g}s_mae": float(np.abs(p[tail] - y[tail]).mean()),
                  f"last_{args.tail_s:g}s_bias": float((p[tail] - y[tail]).mean())}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
