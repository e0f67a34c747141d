"""Heap growth of offline GVF training (prints one JSON line).

Runs ``GVFTrainer.train_step`` (one GVF and one discriminator update, the step records of
``GVFTrainer.history`` included, as the train app does) for ``--updates`` updates on a dataset
and reads glibc's main arena (``mallinfo2``) before and after: the heap's size, the part in use
and the free part. A held tensor shows as growing ``in use``; fragmentation (freed blocks that
the next updates cannot reuse) as a growing heap with ``in use`` flat, which is what the
trainer's history of 0-d tensors did with three stacked frames before session 15
(docs/results_readable.md, section 6): about 1 MB more heap an update.

Figure: ``gvf_heap_growth_mb_per_1000_updates`` (value), measured after a warm-up of
``--warmup-updates`` updates (the first batches fill the heap once). Baseline, in the same run:
the same training that also keeps each step's record as a dict of 0-d tensors in a list of at
most ``--history-size`` (what ``GVFTrainer.history`` was before session 15). Each side runs in
its own child process (the heap is the process's). Needs glibc; on another C library it prints
the error and exits 2.

Usage: python bench/bench_heap.py [--dataset DIR] [--frame-lags 0 10 20] [--updates 600]
    (default dataset: a synthetic one of 4,000 rows of 60x120 images in /tmp, deleted after)
"""

from __future__ import annotations

import argparse
import ctypes
import json
import shutil
import subprocess
import sys
import tempfile
import time

import torch

from gvfrl.data.dataset import open_dataset
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.gvf import GVFTrainConfig, GVFTrainer
from gvfrl.gvf.trainer import HISTORY_KEYS


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]


def main_arena() -> dict[str, float]:
    """glibc's main arena now: ``heap_mb`` (sbrk'd), ``in_use_mb``, ``free_mb``, ``mmap_mb``."""
    libc = ctypes.CDLL("libc.so.6")
    libc.mallinfo2.restype = _MallInfo2
    m = libc.mallinfo2()
    return {"heap_mb": m.arena / 1e6, "in_use_mb": m.uordblks / 1e6, "free_mb": m.fordblks / 1e6,
            "mmap_mb": m.hblkhd / 1e6}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", help="a processed dataset folder (default: synthetic, 4,000 rows)")
    p.add_argument("--frame-lags", type=int, nargs="+", default=[0, 10, 20])
    p.add_argument("--updates", type=int, default=600)
    p.add_argument("--warmup-updates", type=int, default=100)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--history-size", type=int, default=10_000)
    p.add_argument("--side", choices=["gvfrl", "tensor_list"], help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.side is None:  # the parent: one child per side, one JSON line
        sides = {}
        for side in ("gvfrl", "tensor_list"):
            out = subprocess.run([sys.executable, __file__, *sys.argv[1:], "--side", side], check=True,
                                 capture_output=True, text=True).stdout
            sides[side] = json.loads(out.strip().splitlines()[-1])
        ours, base = sides["gvfrl"], sides["tensor_list"]
        print(json.dumps({"metric": "gvf_heap_growth_mb_per_1000_updates", "value": ours["growth"],
                          "baseline": base["growth"], "unit": "MB", "frame_lags": args.frame_lags,
                          "updates": args.updates, "batch": args.batch, "dataset": ours["dataset"],
                          "gvfrl": ours, "tensor_list": base}))
        return
    try:
        main_arena()
    except (OSError, AttributeError) as err:
        print(f"bench_heap: needs glibc's mallinfo2 ({err})", file=sys.stderr)
        sys.exit(2)
    torch.set_num_threads(1)
    tmp = tempfile.mkdtemp(prefix="gvfrl_bench_heap_")  # the run's logs (and the synthetic data)
    try:
        if args.dataset:
            ds, _ = open_dataset(args.dataset)
        else:
            ds = make_synthetic_dataset(4000, 60, 120, n_bags=8, seed=0, path=f"{tmp}/data")
        cfg = GVFTrainConfig(capacity=50_000, warmup=200, batch_size=args.batch, gammas=(0.0,), light=True,
                             channels_last=True, total_updates=args.warmup_updates + args.updates,
                             frame_lags=tuple(args.frame_lags), image_hw=tuple(ds.get("pixels").shape[-2:]),
                             history_size=args.history_size, log_every=100, checkpoint_every=0)
        # as the train app runs it: CSV rows every 100 updates, no per-step host read
        trainer = GVFTrainer.offline(cfg, ds, out_dir=f"{tmp}/run")
        trainer.train(args.warmup_updates, trace=False)
        before, t0 = main_arena(), time.time()
        if args.side == "tensor_list":  # the old history: each update's own 0-d metric tensors kept
            kept, update = [], trainer.update

            def update_and_keep():
                metrics = update()
                kept.append({k: metrics[k] for k in HISTORY_KEYS})
                if len(kept) > 2 * args.history_size:
                    del kept[: len(kept) - args.history_size]
                return metrics

            trainer.update = update_and_keep
        trainer.train(args.updates, trace=False)
        after, seconds = main_arena(), time.time() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    growth = (after["heap_mb"] - before["heap_mb"]) / args.updates * 1000
    print(json.dumps({
        "growth": round(growth, 1), "dataset": args.dataset or "synthetic 4000 x 60 x 120",
        "before": {k: round(v, 1) for k, v in before.items()}, "after": {k: round(v, 1) for k, v in after.items()},
        "updates_per_s": round(args.updates / seconds, 1)}))


if __name__ == "__main__":
    main()
