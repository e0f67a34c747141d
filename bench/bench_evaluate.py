"""Benchmark: closed-loop evaluation throughput (simulated seconds per wall second).

Figures (one JSON line each):
- ``eval_sim_s_per_s_serial``: pure pursuit on 4 runs (oval and complex, CCW and CW, 0.4 m/s,
  ``--duration`` s each) in this process, camera rendering included.
- ``eval_sim_s_per_s_workers2``: the same 4 runs in 2 spawned workers (``run_grid``);
  baseline = the serial figure measured in the same invocation, ratio = speed-up (process
  start-up and imports included; on a busy 2-core machine expect < 2).
- ``eval_step_ms_tensordict_actor``: ms per control step with a TensorDict actor (the paper's
  Fig. 10 GVF predictor, light variant, + a linear head; 1 torch thread) against pure
  pursuit (baseline), both including the simulator step and camera rendering.

Run: ``python bench/bench_evaluate.py [--duration 60]``; well under two minutes.
"""
from __future__ import annotations

import argparse
import json
import time

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn

from gvfrl.evaluation.config import EvaluateConfig, GridConfig, PurePursuitPolicyConfig
from gvfrl.evaluation.policies import TensorDictPolicy
from gvfrl.evaluation.runner import RunSpec, make_grid, run_grid, run_one


def _emit(name, value, unit, baseline=None):
    d = {"name": name, "value": round(value, 4), "unit": unit}
    if baseline is not None:
        d.update(baseline=round(baseline, 4), ratio=round(value / baseline, 4))
    print(json.dumps(d), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0, help="s per run")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as the evaluation workers (policy.torch_threads)
    cfg = OmegaConf.structured(EvaluateConfig(
        policy=PurePursuitPolicyConfig(), duration_s=args.duration, progress=False,
        grid=GridConfig(roads=["oval", "complex"], max_speeds=[0.4], directions=["ccw", "cw"])))
    specs = make_grid(cfg)
    sim_s = args.duration * len(specs)
    t0 = time.perf_counter()
    run_grid(cfg, specs, workers=1)
    serial = sim_s / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    run_grid(cfg, specs, workers=2)
    par = sim_s / (time.perf_counter() - t0)
    _emit("eval_sim_s_per_s_serial", serial, "sim s / s")
    _emit("eval_sim_s_per_s_workers2", par, "sim s / s", baseline=serial)

    from gvfrl.modules.networks import make_gvf_predictor
    head = TensorDictModule(nn.Sequential(nn.Linear(8, 2), nn.Tanh()), ["phi"], ["action"])
    actor = TensorDictSequential(make_gvf_predictor(60, 120, 8, light=True), head)
    spec = RunSpec("NN", "oval", "ccw", 0.4, 10.0)
    t0 = time.perf_counter()
    run_one(cfg, spec)
    pp_ms = (time.perf_counter() - t0) / 100 * 1e3
    t0 = time.perf_counter()
    run_one(cfg, spec, policy=TensorDictPolicy(actor))
    nn_ms = (time.perf_counter() - t0) / 100 * 1e3
    _emit("eval_step_ms_tensordict_actor", nn_ms, "ms / step", baseline=pp_ms)


if __name__ == "__main__":
    main()
