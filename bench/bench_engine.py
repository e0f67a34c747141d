"""Training-engine figures: the trainers' step rates against the commit before the engine.

Each trainer (offline GVF, BCQ on psi, E2E-BCQ, the GVF-DDPG update) runs its own ``train_step``
for a few seconds in a child process, once with this checkout's ``gvfrl`` and once with the
code of ``--baseline-commit`` (checked out into a temporary ``git worktree``), alternating
rounds and keeping each side's best; the ratio is ours / baseline (1.0 = no change). The
replay-storage row compares ``replay.storage=device`` (an in-memory copy, on ``--device``)
with today's host memmap path, in the same process.

    python bench/bench_engine.py                    # against a32dfee (before the engine)
    python bench/bench_engine.py --rounds 3 --seconds 4

Prints one JSON line per figure (name, value, unit, baseline, ratio).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r'''
import json, sys, time
import torch
torch.set_num_threads(1)
from tensordict import TensorDict
from gvfrl.data.synthetic import make_synthetic_dataset
which, seconds = sys.argv[1], float(sys.argv[2])
H, W = 60, 120

class Psi:
    def __init__(self):
        self.generator = torch.Generator().manual_seed(0)
    def sample(self, b):
        g = self.generator
        z = torch.zeros(b, 1, dtype=torch.bool)
        return TensorDict({"psi": torch.randn(b, 11, generator=g), "action": torch.rand(b, 2, generator=g) * 0.4 + 0.1,
                           "next": {"psi": torch.randn(b, 11, generator=g), "reward": torch.randn(b, 1, generator=g),
                                    "done": z, "terminated": z}}, [b])

def make():
    if which.startswith("gvf_"):
        from gvfrl.gvf import GVFTrainConfig, GVFTrainer
        ds = make_synthetic_dataset(3000, H, W, n_bags=3, seed=0)
        cfg = GVFTrainConfig(capacity=2000, warmup=1000, batch_size=128, total_updates=10**9,
                             light=which == "gvf_light", log_every=100, checkpoint_every=0)
        return GVFTrainer.offline(cfg, ds).train_step
    if which == "bcq_psi":
        from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer
        tr = BCQTrainer(BCQTrainConfig(total_updates=10**9, log_every=100, checkpoint_every=0), Psi(), 11)
        return tr.train_step
    if which == "e2e_bcq":
        from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer, ImageTransitions, make_e2e_extractor
        ds = make_synthetic_dataset(600, H, W, n_bags=2, seed=0)
        ext = make_e2e_extractor(H, W, light=True)
        cfg = BCQTrainConfig(total_updates=10**9, log_every=100, checkpoint_every=0, light=True)
        tr = BCQTrainer(cfg, ImageTransitions(ds), ext.module.out_features, feature_extractor=ext)
        return tr.train_step
    raise SystemExit(f"unknown {which}")

step = make()
for _ in range(3):
    step()
n, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < seconds:
    step()
    n += 1
print(json.dumps({"rate": n / (time.perf_counter() - t0)}))
'''

UNITS = {"gvf_light": "updates/s", "gvf_paper": "updates/s", "bcq_psi": "updates/s", "e2e_bcq": "updates/s"}


def emit(name, value, unit, baseline=None, **extra):
    rec = {"name": name, "value": round(value, 3), "unit": unit}
    if baseline is not None:
        rec.update(baseline=round(baseline, 3), ratio=round(value / baseline, 3))
    rec.update(extra)
    print(json.dumps(rec), flush=True)


def child_rate(code_root: Path, which: str, seconds: float) -> float:
    env = {**os.environ, "PYTHONPATH": str(code_root), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD, which, str(seconds)], env=env, cwd=code_root,
                         capture_output=True, text=True, timeout=900)
    if out.returncode:
        raise RuntimeError(f"{which} in {code_root} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])["rate"]


def bench_trainers(baseline_root: Path, rounds: int, seconds: float, which: list[str]) -> None:
    for w in which:
        best = {"ours": 0.0, "base": 0.0}
        for _ in range(rounds):
            best["base"] = max(best["base"], child_rate(baseline_root, w, seconds))
            best["ours"] = max(best["ours"], child_rate(ROOT, w, seconds))
        emit(f"engine_{w}_train_step_per_s", best["ours"], UNITS[w], best["base"], rounds=rounds)


def bench_storage(rows: int, seconds: float, device: str) -> None:
    """rho-drawn batches/s (s and s' images) from the device-resident copy vs the memmap."""
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "bench"))
    import time

    import torch
    from gvfrl.data import make_offline_replay
    from bench_gvf import write_dataset  # the 500k memmap of bench_gvf's sampling figure
    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="bench_engine_", dir="/tmp"))
    try:
        ds = write_dataset(tmp, rows)
        rates = {}
        for storage in ("host", "device"):
            replay = make_offline_replay(ds, rows, flip=True, storage=storage, device=device,
                                         generator=torch.Generator().manual_seed(0))
            tr = replay.transition_rows()
            vindex = replay.virtual_index(tr, torch.rand(tr.numel()) < 0.5)
            g = torch.Generator().manual_seed(1)
            for chunk, rho in zip(vindex.split(50_000), (torch.rand(vindex.numel(), generator=g) * 5 + 0.01).split(50_000)):
                replay.extend(chunk, rho=rho)
            replay.sample(128, "rho")
            best = 0.0
            for _ in range(2):
                n, t0 = 0, time.perf_counter()
                while time.perf_counter() - t0 < seconds:
                    replay.sample(128, "rho")
                    n += 1
                best = max(best, n / (time.perf_counter() - t0))
            rates[storage] = best
            del replay
        emit(f"replay_storage_device_{device}_batches_per_s_{rows // 1000}k", rates["device"], "batches/s",
             rates["host"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--baseline-commit", default="a32dfee", help="the commit before the engine")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--which", default="gvf_light,gvf_paper,bcq_psi,e2e_bcq")
    parser.add_argument("--rows", type=int, default=500_000, help="replay size of the storage figure")
    parser.add_argument("--device", default="cpu", help="device of the replay.storage=device figure")
    parser.add_argument("--skip-trainers", action="store_true")
    parser.add_argument("--skip-storage", action="store_true")
    args = parser.parse_args()
    if not args.skip_trainers:
        wt = Path(tempfile.mkdtemp(prefix="gvfrl_base_", dir="/tmp")) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(wt), args.baseline_commit],
                       check=True)
        try:
            bench_trainers(wt, args.rounds, args.seconds, [w for w in args.which.split(",") if w])
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], check=False)
    if not args.skip_storage:
        bench_storage(args.rows, args.seconds, args.device)


if __name__ == "__main__":
    main()
