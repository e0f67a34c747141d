"""Benchmark of the batch augmentations (gvfrl.data.augment); one JSON line per figure.

Cost per sampled batch of 128 transitions (s and s', uint8 1 x 60 x 120 each) of
``random_shift``, ``random_photometric`` and both (``augment_batch``), against the existing
flip in the same run: ``gvfrl.data.flip_`` mirroring every row of the same batch (pixels of s
and s' plus the negated labels and steering). Each operation is timed in blocks of
``--calls`` calls, the blocks of the operations alternated, the fastest block of each kept
(microseconds per batch). With ``--device cuda`` the batch and the generator live on the GPU
and each block ends with a synchronize.

Usage: python bench/bench_augment.py [--quick] [--device cpu|cuda] [--threads T]
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from tensordict import TensorDict

from gvfrl.data import flip_
from gvfrl.data.augment import augment_batch, random_photometric, random_shift

B, H, W = 128, 60, 120


def emit(name, value, unit, baseline=None):
    line = {"name": name, "value": round(value, 3), "unit": unit}
    if baseline is not None:
        line["baseline"] = round(baseline, 3)
        line["ratio"] = round(value / baseline, 3)
    print(json.dumps(line), flush=True)


def make_batch(device) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    img = lambda: torch.randint(0, 256, (B, 1, H, W), dtype=torch.uint8, generator=g)  # noqa: E731
    td = TensorDict({"pixels": img(), "speed": torch.rand(B, 1, generator=g),
                     "last_action": torch.rand(B, 2, generator=g),
                     "action": torch.rand(B, 2, generator=g),
                     "next": {"pixels": img(), "speed": torch.rand(B, 1, generator=g),
                              "last_action": torch.rand(B, 2, generator=g),
                              "cumulant": torch.rand(B, 2, generator=g)}}, [B])
    return td.to(device)


def time_blocks(ops: dict, calls: int, seconds: float, device) -> dict:
    """Fastest block (us per call) of each op; blocks of the ops alternate."""
    sync = torch.cuda.synchronize if torch.device(device).type == "cuda" else (lambda: None)
    best = {k: float("inf") for k in ops}
    for fn in ops.values():  # warm up
        fn()
    sync()
    t_end = time.perf_counter() + seconds
    rounds = 0
    while rounds < 3 or time.perf_counter() < t_end:
        for k, fn in ops.items():
            sync()
            t = time.perf_counter()
            for _ in range(calls):
                fn()
            sync()
            best[k] = min(best[k], (time.perf_counter() - t) / calls * 1e6)
        rounds += 1
    return best


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="shorter timings")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (CPU)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    td = make_batch(dev)
    gen = torch.Generator(device=dev).manual_seed(0)
    px, nx = td["pixels"], td["next", "pixels"]
    ops = {
        "flip": lambda: flip_(td.clone(False)),
        "shift": lambda: random_shift(px, nx, gen),
        "photometric": lambda: random_photometric(px, nx, gen),
        "shift+photometric": lambda: augment_batch(td.clone(False), ["shift", "photometric"], gen),
    }
    best = time_blocks(ops, calls=10 if args.quick else 50, seconds=1.0 if args.quick else 5.0,
                       device=dev)
    tag = f"{dev.type}, batch {B} x (s, s') 1x{H}x{W} uint8"
    emit(f"augment flip_ (baseline), {tag}", best["flip"], "us/batch")
    for k in ("shift", "photometric", "shift+photometric"):
        emit(f"augment {k} vs flip_, {tag}", best[k], "us/batch", best["flip"])


if __name__ == "__main__":
    main()
