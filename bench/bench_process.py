"""Bag processing benchmark: full-HD JPEG frames/s (the pipeline's checked fast path vs the
straightforward baseline and vs the unchecked OpenCV fast path, same run), the gain of two
worker processes, storage per step, and the projection to the paper's 40 hours (1.44 M
steps). One JSON line per figure.

The bags hold real simulator frames (``render_sensor`` at 1920x1080, JPEG quality 90), 20
distinct frames cycled, with the synthetic circle drive's poses and commands, written with
rosbags. The machine's cores are shared with other work: the load average is reported.

Usage: python bench/bench_process.py [--frames 600] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from gvfrl.bags.build import build_dataset
from gvfrl.bags.config import BagTopicsConfig, ProcessConfig, RoadSpec
from gvfrl.bags.images import decode_checked, decode_compressed, decode_fast, decode_reference
from gvfrl.bags.labels import save_waypoints
from gvfrl.bags.synthetic import CircleDrive, circle_waypoints
from gvfrl.bags.writer import BagWriter

T0 = 1_700_000_000_000_000_000


def sim_jpegs(n: int = 20, quality: int = 90) -> list[bytes]:
    """``n`` full-HD sensor frames of the simulated Jackal driving the circle, JPEG-encoded."""
    from gvfrl.envs.jackal import JackalLaneEnv

    env = JackalLaneEnv(road="circle", direction="ccw")
    env.reset(seed=0)
    out = []
    for k in range(n):
        for _ in range(3):
            env.sim.step(np.array([0.3 * np.sin(k), 0.4], np.float32))
        ok, buf = cv2.imencode(".jpg", env.sim.render_sensor(), [cv2.IMWRITE_JPEG_QUALITY, quality])
        out.append(buf.tobytes())
    return out


def write_bag(path: Path, jpegs: list[bytes], n_frames: int) -> None:
    """A ROS1 bag: ``n_frames`` camera frames at 10 Hz, poses at ~7 Hz, commands at 10 Hz."""
    drive = CircleDrive()
    rng = np.random.default_rng(0)
    ns = lambda s: T0 + int(round(s * 1e9))  # noqa: E731
    next_pose = 0.0
    with BagWriter(path, "ros1", BagTopicsConfig()) as w:
        for k in range(n_frames):
            t = 0.1 * k
            while next_pose <= t:
                x, y, yaw = drive.pose(next_pose)
                w.write_pose(ns(next_pose), ns(next_pose), float(x), float(y), float(yaw))
                next_pose += float(rng.uniform(0.5, 1.5)) / 7.0
            w.write_action(ns(t), ns(t), 0.0, 0.4)
            w.write_jpeg(ns(t) + 4_000_000, ns(t), jpegs[k % len(jpegs)])


def _decode_many(jpegs: list[bytes], n: int) -> float:
    """Seconds to decode ``n`` frames (cycling ``jpegs``) with the pipeline's (checked) fast
    path, in this process."""
    cv2.setNumThreads(1)
    cfg = ProcessConfig().image
    t = time.perf_counter()
    for i in range(n):
        decode_compressed(jpegs[i % len(jpegs)], cfg)
    return time.perf_counter() - t


def decode_scaling(jpegs: list[bytes], n: int = 300) -> tuple[float, float]:
    """(frames/s in one process, frames/s in two spawned processes with a warm pool)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    t1 = _decode_many(jpegs, n)
    with cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as ex:
        list(ex.map(_decode_many, [jpegs, jpegs], [1, 1]))  # start both workers
        t = time.perf_counter()
        list(ex.map(_decode_many, [jpegs, jpegs], [n, n]))
        t2 = time.perf_counter() - t
    return n / t1, 2 * n / t2


def run(bags: list[Path], out: Path, wp: Path, fast: bool, workers: int) -> tuple[float, dict]:
    cfg = ProcessConfig(inputs=[str(b) for b in bags], out=str(out), overwrite=True, workers=workers, progress=False,
                        roads=[RoadSpec(pattern="*", waypoints=str(wp))])
    cfg.image.fast = fast
    t = time.perf_counter()
    meta = build_dataset(cfg, verbose=False)
    return time.perf_counter() - t, meta


def emit(**kw) -> None:
    print(json.dumps(kw), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=600, help="frames per bag (two bags)")
    ap.add_argument("--keep", default=None, help="work folder to keep (default: a temp folder)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    # import the dataset writer's torch/tensordict before timing (not at module level: spawned
    # workers re-import this module and need none of it)
    import tensordict  # noqa: F401

    work = Path(args.keep or tempfile.mkdtemp(prefix="bench_process_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        jpegs = sim_jpegs()
        cfg = ProcessConfig().image
        # decode only, one process, on the same frames: the pipeline's checked fast path (strict
        # simplejpeg, scaled gray), the checked reference (strict simplejpeg, full colour), the
        # unchecked OpenCV fast path (before the integrity check) and the OpenCV reference path;
        # interleaved rounds so that load from other work hits all four alike
        ref_cfg = ProcessConfig().image
        ref_cfg.fast = False
        paths = {"checked": lambda j: decode_checked(j, cfg), "checked_ref": lambda j: decode_compressed(j, ref_cfg),
                 "unchecked": lambda j: decode_fast(j, cfg), "reference": lambda j: decode_reference(j, cfg)}
        secs = dict.fromkeys(paths, 0.0)
        out = {k: [] for k in paths}
        reps = 10
        for _ in range(reps):
            for k, fn in paths.items():
                t = time.perf_counter()
                out[k] += [fn(j) for j in jpegs]
                secs[k] += time.perf_counter() - t
        n = reps * len(jpegs)
        fps = {k: n / v for k, v in secs.items()}
        mad = float(np.mean([np.abs(a.astype(float) - b).mean() for a, b in zip(out["checked"], out["reference"])]))
        same = all(np.array_equal(a, b) for a, b in zip(out["checked"], out["unchecked"]))
        emit(name="decode_full_hd_jpeg_fps_1proc", value=round(fps["checked"], 1), unit="frames/s",
             baseline=round(fps["reference"], 1), ratio=round(fps["checked"] / fps["reference"], 2),
             mad_gray_levels=round(mad, 3), jpeg_kb=round(np.mean([len(j) for j in jpegs]) / 1024, 1),
             note="checked fast path (strict libjpeg-turbo via simplejpeg, scaled gray) vs the reference path "
                  "(OpenCV full colour decode, cvtColor, crop, resize)")
        emit(name="decode_checked_vs_unchecked_fps_1proc", value=round(fps["checked"], 1), unit="frames/s",
             baseline=round(fps["unchecked"], 1), ratio=round(fps["checked"] / fps["unchecked"], 2),
             pixel_identical=same, unchecked_vs_reference=round(fps["unchecked"] / fps["reference"], 2),
             checked_reference_fps=round(fps["checked_ref"], 1),
             note="checked = strict decode + SOI/EOI check; unchecked = OpenCV IMREAD_REDUCED_GRAYSCALE (the "
                  "fast path before the integrity check); checked_reference = image.fast=false")

        f1, f2 = decode_scaling(jpegs)
        emit(name="decode_full_hd_jpeg_fps_2procs", value=round(f2, 1), unit="frames/s", baseline=round(f1, 1),
             ratio=round(f2 / f1, 2), cores=os.cpu_count(), loadavg_1min=round(os.getloadavg()[0], 2),
             note="checked fast path, warm pool of 2 spawned processes (no start-up); cores shared with other work")

        bags = [work / "a.bag", work / "b.bag"]
        for b in bags:
            if not b.exists():
                write_bag(b, jpegs, args.frames)
        wp = work / "circle.csv"
        save_waypoints(wp, circle_waypoints(1.5, 400))
        t_f1, meta = run(bags, work / "ds_fast", wp, True, 1)
        t_r1, _ = run(bags, work / "ds_ref", wp, False, 1)
        rows = meta["n_rows"]
        from gvfrl.data.dataset import open_dataset

        a, _ = open_dataset(work / "ds_fast")
        b_, _ = open_dataset(work / "ds_ref")
        mad_ds = float((a["pixels"].float() - b_["pixels"].float()).abs().mean())
        emit(name="process_full_hd_fps_1worker", value=round(rows / t_f1, 1), unit="frames/s",
             baseline=round(rows / t_r1, 1), ratio=round(t_r1 / t_f1, 2), mad_gray_levels=round(mad_ds, 3),
             rows=rows, note="end to end: read ROS1 bag, sync, label, checks, decode, write memmap dataset; "
                             "baseline image.fast=false (checked full-resolution colour decode)")
        t_f2, _ = run(bags, work / "ds_fast2", wp, True, 2)
        load = os.getloadavg()[0]
        emit(name="process_full_hd_fps_2workers", value=round(rows / t_f2, 1), unit="frames/s",
             baseline=round(rows / t_f1, 1), ratio=round(t_f1 / t_f2, 2), cores=os.cpu_count(),
             loadavg_1min=round(load, 2), note="one process per bag (spawn); cores shared with other work")
        files = [p for p in (work / "ds_fast").rglob("*") if p.is_file()]
        size = sum(p.stat().st_size for p in files)
        emit(name="storage_bytes_per_step", value=round(size / rows, 1), unit="B/step", pixels_only=60 * 120,
             note="whole dataset folder (data/, meta.json, waypoints/, summary.txt)")
        steps = 1_440_000
        best, how = max((rows / t_f1, "1 worker"), (rows / t_f2, "2 workers"))
        emit(name="projection_40h_processing_time", value=round(steps / best / 3600, 2), unit="h",
             note=f"1.44M steps at {best:.0f} frames/s (best measured end to end: {how}; this machine, shared cores)")
        emit(name="projection_40h_disk", value=round(steps * size / rows / 1e9, 2), unit="GB")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
