"""The BCQ update's pieces that docs/bcq.md quotes (one JSON line each).

* ``bcq_soft_update_ms``: one target update of BCQ's actor and twin critics (hidden 256,
  psi 11), :class:`gvfrl.objectives.FusedSoftUpdate` against TorchRL's ``SoftUpdate``.
* ``bcq_target_mlp_us_fp32`` / ``_bf16``: one BCQ critic member (13 -> 256 -> 256 -> 1) on the
  1,280 target rows without gradient, :func:`gvfrl.modules.networks.mlp_no_grad` (Linear+ReLU
  pairs as one oneDNN matmul with a ReLU post-op) against the module's own forward; bf16
  under CPU autocast.
* ``matmul_1280x256x256_gflops``: float32 ``x @ W.T`` of the target's hidden layer, the
  arithmetic floor of the target pass (GFLOP/s, higher is better).

Timings: fastest of 5 repetitions of a loop, the two sides alternated; ``ratio`` is the
speed-up (baseline time / ours). Usage:
python bench/bench_bcq_parts.py [--threads T]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import torch
from torchrl.objectives import SoftUpdate

from gvfrl.agents import make_bcq_networks
from gvfrl.modules.networks import mlp_no_grad
from gvfrl.objectives import BCQLoss, FusedSoftUpdate

LOW = torch.tensor([-math.pi / 2, 0.1])
HIGH = torch.tensor([math.pi / 2, 0.6])
ROWS = 1280  # batch 128 x 10 action samples


def emit(name, value, unit, baseline=None, **extra):
    """One JSON line; for times, ``ratio`` is the speed-up: baseline time / ours."""
    line = {"name": name, "value": round(value, 3), "unit": unit}
    if baseline is not None:
        line.update(baseline=round(baseline, 3), ratio=round(baseline / value, 3))
    line.update(extra)
    print(json.dumps(line), flush=True)


def best_times(fns, reps: int, rounds: int = 5) -> list[float]:
    """Seconds per call of each function: fastest loop of ``reps`` calls, functions alternated."""
    for fn in fns:
        for _ in range(max(3, reps // 10)):
            fn()
    best = [float("inf")] * len(fns)
    for _ in range(rounds):
        for k, fn in enumerate(fns):
            t = time.perf_counter()
            for _ in range(reps):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t) / reps)
    return best


def loss_and_nets():
    torch.manual_seed(0)
    nets = make_bcq_networks(11, LOW, HIGH, hidden=256, latent_dim=4)
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, bounds=(LOW, HIGH), num_action_samples=10)
    loss.make_value_estimator(gamma=0.99)
    return loss, nets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    (la, _), (lb, _) = loss_and_nets(), loss_and_nets()
    plain, fused = SoftUpdate(la, tau=0.005), FusedSoftUpdate(lb, tau=0.005)
    t_plain, t_fused = best_times([plain.step, fused.step], 200)
    emit("bcq_soft_update_ms", t_fused * 1e3, "ms", t_plain * 1e3, baseline_kind="torchrl SoftUpdate")

    _, nets = loss_and_nets()
    member = nets.qvalue.members[0]
    x = torch.randn(ROWS, 13)
    for label, autocast in (("fp32", False), ("bf16", True)):
        def module():
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
                member(x)

        def fused_mlp():
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
                mlp_no_grad(member, x)

        t_mod, t_fused = best_times([module, fused_mlp], 200)
        emit(f"bcq_target_mlp_us_{label}", t_fused * 1e6, "us", t_mod * 1e6,
             baseline_kind="the module's forward (nn.Linear + nn.ReLU)", rows=ROWS)

    a, w = torch.randn(ROWS, 256), torch.randn(256, 256)
    (t_mm,) = best_times([lambda: a @ w.t()], 200)
    emit("matmul_1280x256x256_gflops", 2 * ROWS * 256 * 256 / t_mm / 1e9, "GFLOP/s", ms=round(t_mm * 1e3, 3))


if __name__ == "__main__":
    main()
