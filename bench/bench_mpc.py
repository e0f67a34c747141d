"""Benchmark: MPC baseline solve time per 10 Hz control step (casadi Opti + IPOPT, 5-step horizon).

Closed loop on a 1.5 m circle (0.4 m/s, the paper's tuning speed) with the unicycle model and
AMCL-like pose noise (2 cm, 0.02 rad); the control period is 100 ms. Prints one JSON line per
figure: median and p99 solve time (ms) over the steps after the first (the first solve builds
IPOPT's structures), and the fraction of steps IPOPT converged.

Run: ``python bench/bench_mpc.py [--steps N]``; a few seconds.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from gvfrl.control import MPCController, noisy_pose


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    radius, dt = 1.5, 0.1
    th = np.linspace(0.0, 2 * np.pi, 2000, endpoint=False)
    mpc = MPCController(np.column_stack([radius * np.cos(th), radius * np.sin(th)]))
    rng = np.random.default_rng(0)
    x, y, yaw = radius + 0.1, 0.0, math.pi / 2
    times, ok = [], []
    for _ in range(args.steps):
        obs = noisy_pose((x, y, yaw), rng)
        t0 = time.perf_counter()
        steer, v = mpc(obs)
        times.append(time.perf_counter() - t0)
        ok.append(mpc.last_info["success"])
        omega = mpc.yaw_rate_per_steer * float(steer)
        x, y, yaw = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw + omega * dt
    ms = np.array(times[1:]) * 1e3
    common = {"steps": args.steps - 1, "horizon": mpc.horizon, "period_ms": 100.0}
    print(json.dumps({"name": "mpc_solve_ms_median", "value": round(float(np.median(ms)), 3), "unit": "ms", **common}))
    print(json.dumps({"name": "mpc_solve_ms_p99", "value": round(float(np.percentile(ms, 99)), 3), "unit": "ms", **common}))
    print(json.dumps({"name": "mpc_solve_success_fraction", "value": round(float(np.mean(ok[1:])), 4), "unit": "fraction", **common}))


if __name__ == "__main__":
    main()
