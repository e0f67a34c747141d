"""The GPU rate ceiling of every offline learner, from what one update does (no GPU needed).

No GPU was lent to this project's sessions, so ``bench_gpu.py`` (the measured GPU figures) has
not run. This script gives the bound instead: it runs a few updates of each learner on the CPU
under a dispatch-mode counter of the aten kernels it executes (views and metadata ops left
out) and of their matmul and convolution FLOPs (torch's ``flop_counter`` formulas, forward and
backward), and converts them into an upper bound on updates/s for a GPU:

    seconds per update >= max(FLOPs / peak FLOP/s, kernels * seconds per kernel)

* ``peak``: H100 SXM dense tensor-core bf16, 989 TFLOP/s (NVIDIA's datasheet); the FLOP floor
  uses it for every variant, so it is a floor for float32 too.
* ``seconds per kernel``: 2 us, the average kernel time of a small-model RL update replayed as
  a CUDA graph (pytorch/rl PR #4216: ~7,500 launches per DreamerV3 update against 14.7 ms of
  kernel time; ``../shared/notes/gpu.md``). Eager PyTorch is slower: the host dispatches each
  kernel (about 5-10 us), so the launch floor of an eager update is several times this one.

The real rate is lower than the ceiling (memory traffic, kernels longer than 2 us, the host
loop). Each line also gives the hours of the paper's scale (5M updates a GVF or BCQ stage, 10M
for E2E-BCQ) and of the issue's (50k, 100k) at the ceiling, the CPU rate of the same FLOPs at
this machine's float32 matmul peak (158 GFLOP/s a core, ``bench_bcq_parts``), and the eager
host floor: the kernels times this machine's host cost of dispatching one small op (an eager
CUDA update pays at least that, plus the launch itself).

    python bench/bench_gpu_floor.py            # about 10 s; one JSON line per learner and size
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import flop_registry

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

H, W = 60, 120
PEAK_FLOPS = 989e12          # H100 SXM, dense bf16 tensor cores
SECONDS_PER_KERNEL = 2e-6    # CUDA-graph replay of small kernels (see the docstring)
CPU_PEAK_FLOPS = 158e9       # this machine's float32 matmul, one core (bench_bcq_parts)
METADATA = {"detach", "empty", "empty_strided", "empty_like", "lift_fresh", "alias", "_to_copy_meta",
            "set_", "resize_", "_local_scalar_dense", "is_nonzero", "sym_size", "sym_stride", "size", "stride"}


class KernelCounter(TorchDispatchMode):
    """Counts the aten ops that launch work (views and allocation/metadata ops excluded), the
    host synchronisations (``_local_scalar_dense``: ``.item()`` and friends) and the matmul and
    convolution FLOPs (torch's ``flop_counter`` formulas, and oneDNN's fused Linear + activation of the BCQ
    target; ``FlopCounterMode`` itself cannot track TensorDictModules)."""

    def __init__(self):
        super().__init__()
        self.kernels = 0
        self.syncs = 0
        self.flops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        packet = func.overloadpacket
        name = packet.__name__
        if name == "_local_scalar_dense":
            self.syncs += 1
        elif not (func.is_view or name in METADATA):
            self.kernels += 1
        if packet in flop_registry:
            self.flops += flop_registry[packet](*args, **kwargs, out_val=out)
        elif name == "_linear_pointwise":  # oneDNN Linear + activation (CPU; addmm + relu on CUDA)
            x, w = args[0], args[1]
            self.flops += 2 * x.numel() // x.shape[-1] * w.shape[0] * w.shape[1]
        return out


def count(step, steps: int = 3) -> tuple[float, float, float]:
    """(FLOPs, kernels, host syncs) per call of ``step``, averaged over ``steps`` after one warm call."""
    step()
    kern = KernelCounter()
    with kern:
        for _ in range(steps):
            step()
    return kern.flops / steps, kern.kernels / steps, kern.syncs / steps


def gvf_step(light: bool, tmp: Path, precision: str = "fp32"):
    from gvfrl.data.synthetic import make_synthetic_dataset
    from gvfrl.gvf import GVFTrainConfig, GVFTrainer
    ds = make_synthetic_dataset(600, H, W, n_bags=2, seed=0, path=tmp / f"gvf_{light}")
    cfg = GVFTrainConfig(capacity=600, warmup=300, batch_size=128, total_updates=10**9, light=light,
                         precision=precision, log_every=10**6, checkpoint_every=0)
    return GVFTrainer.offline(cfg, ds, device="cpu", replay_storage="device").train_step


def bcq_psi_step():
    from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer
    from bench_gpu import PsiOnDevice
    cfg = BCQTrainConfig(total_updates=10**9, log_every=10**6, checkpoint_every=0)
    return BCQTrainer(cfg, PsiOnDevice(torch.device("cpu"), n=2000), 11, device="cpu").train_step


def e2e_step(light: bool, tmp: Path):
    from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer, ImageTransitions, make_e2e_extractor
    from gvfrl.data.synthetic import make_synthetic_dataset
    ds = make_synthetic_dataset(600, H, W, n_bags=2, seed=0, path=tmp / f"e2e_{light}")
    cfg = BCQTrainConfig(total_updates=10**9, log_every=10**6, checkpoint_every=0, light=light)
    ext = make_e2e_extractor(H, W, light=light)
    return BCQTrainer(cfg, ImageTransitions(ds), ext.module.out_features, feature_extractor=ext,
                      device="cpu").train_step


def host_dispatch_seconds(n: int = 20000) -> float:
    """This machine's host cost of dispatching one small aten op (best of 5 runs of ``n``
    one-element adds): the part of an eager CUDA launch that CUDA graphs remove."""
    import time
    a, b, c = torch.ones(1), torch.ones(1), torch.empty(1)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            torch.add(a, b, out=c)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def emit(name: str, flops: float, kernels: float, syncs: float, paper_updates: float, issue_updates: float,
         dispatch_s: float) -> None:
    flop_s, launch_s = flops / PEAK_FLOPS, kernels * SECONDS_PER_KERNEL
    per_update = max(flop_s, launch_s)
    print(json.dumps({
        "name": f"gpu_ceiling_{name}", "value": round(1 / per_update, 1), "unit": "updates/s",
        "bound": "launch" if launch_s >= flop_s else "flops",
        "gflop_per_update": round(flops / 1e9, 3), "kernels_per_update": round(kernels),
        "host_syncs_per_update": round(syncs, 1),
        "eager_host_floor_us": round(kernels * dispatch_s * 1e6, 1),
        "flop_floor_us": round(flop_s * 1e6, 2), "launch_floor_us": round(launch_s * 1e6, 1),
        "paper_scale_hours_at_ceiling": round(paper_updates * per_update / 3600, 2),
        "issue_scale_minutes_at_ceiling": round(issue_updates * per_update / 60, 2),
        "cpu_floor_updates_per_s": round(CPU_PEAK_FLOPS / flops, 2),
        "assumptions": "H100 SXM 989 TFLOP/s bf16 dense; 2 us per kernel (CUDA graphs)"}), flush=True)


def main() -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    torch.set_num_threads(1)
    torch.manual_seed(0)
    d = host_dispatch_seconds()
    with tempfile.TemporaryDirectory(prefix="gpu_floor_") as folder:
        tmp = Path(folder)
        for light, label in ((True, "light"), (False, "paper")):
            emit(f"gvf_update_{label}", *count(gvf_step(light, tmp)), 5e6, 5e4, d)
        emit("bcq_psi_update", *count(bcq_psi_step()), 5e6, 5e4, d)
        for light, label in ((True, "light"), (False, "paper")):
            emit(f"e2e_bcq_update_{label}", *count(e2e_step(light, tmp), steps=2), 1e7, 1e5, d)


if __name__ == "__main__":
    main()
