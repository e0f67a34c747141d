"""``build_dataset``: run the two-pass pipeline over all bags and write the dataset atomically.

The dataset layout is the one of ``docs/conventions.md`` ("The processed dataset"). Writing
happens in ``<out>.tmp-<pid>``; the folder is renamed to ``<out>`` only when complete (and an
existing ``<out>`` is replaced only with ``overwrite=True``). Any exception removes the
temporary folder; a killed process leaves only a ``*.tmp-<pid>`` folder, which
:func:`gvfrl.data.dataset.open_dataset` refuses (no ``complete`` flag in its meta.json).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing as mp
import os
import queue
import shutil
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .config import ProcessConfig, validate_process
from .errors import BagError
from .labels import load_waypoints, save_waypoints
from .reader import bag_name
from .pipeline import BagPlan, default_workers, fill_bag, find_bags, plan_bag, resolve_roads, worker_env
from ..data.dataset import EXPECTED

__all__ = ["build_dataset", "format_summary", "DATASET_VERSION", "KEYS"]

DATASET_VERSION = 1
KEYS = tuple(EXPECTED)  # the dataset layout (docs/conventions.md), defined once


class _Runner:
    """Runs jobs serially (one worker) or on one spawned process pool shared by both passes."""

    def __init__(self, workers: int, n_jobs: int):
        self.q = None
        self.ex = None
        if workers > 1 and n_jobs > 1:
            ctx = mp.get_context("spawn")
            self.q = ctx.Queue()
            self.ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=worker_env,
                                             initargs=(self.q,))
        else:
            self.q = queue.SimpleQueue()

    def close(self) -> None:
        if self.ex is not None:
            self.ex.shutdown(wait=True, cancel_futures=True)
            self.ex = None

    def run(self, fn, jobs, on_done, pbar=None, serial_kwargs=None):
        """``fn(*args)`` for each (key, args); ``on_done(key, result or exception)``."""
        if self.ex is None:
            for key, args in jobs:
                try:
                    res = fn(*args, **(serial_kwargs or {}))
                except Exception as err:  # noqa: BLE001 - handed to on_done
                    res = err
                if pbar is not None:
                    _drain(self.q, pbar)
                on_done(key, res)
            return
        futs = {self.ex.submit(fn, *args): key for key, args in jobs}
        pending = set(futs)
        while pending:
            finished, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            if pbar is not None:
                _drain(self.q, pbar)
            for f in finished:
                err = f.exception()
                on_done(futs[f], err if err is not None else f.result())
        if pbar is not None:
            time.sleep(0.05)
            _drain(self.q, pbar)


def _drain(q, pbar):
    while True:
        try:
            pbar.update(q.get_nowait())
        except queue.Empty:
            return


def format_summary(bags: list[dict], skipped: list[dict]) -> str:
    """A fixed-width table of the per-bag summary plus the skipped bags and their reasons."""
    cols = ["bag", "road", "direction", "frames", "rows", "duration_s", "gaps", "dropped_frames", "segments",
            "pose_rate_hz"]
    table = [cols] + [[str(b.get(c, "")) for c in cols] for b in bags]
    if bags:
        table.append(["TOTAL", "", "", str(sum(b["frames"] for b in bags)), str(sum(b["rows"] for b in bags)),
                      f"{sum(b['duration_s'] for b in bags):.1f}", str(sum(b["gaps"] for b in bags)),
                      str(sum(b["dropped_frames"] for b in bags)), str(sum(b["segments"] for b in bags)), ""])
    w = [max(len(r[i]) for r in table) for i in range(len(cols))]
    lines = ["  ".join(v.ljust(w[i]) for i, v in enumerate(r)) for r in table]
    for s in skipped:
        lines.append(f"SKIPPED {s['bag']}: {s['reason']}")
    return "\n".join(lines)


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not overwrite:
        raise FileExistsError(f"out={out} already exists; pass overwrite=true to replace it")


def build_dataset(cfg: ProcessConfig, verbose: bool = True) -> dict:
    """Process the bags of ``cfg.inputs`` into the dataset ``cfg.out``; returns meta.json's content.

    Raises:
        BagError: a bad bag (unless ``skip_bad_bags``); FileExistsError: ``out`` exists and not
        ``overwrite``; ValueError: a bad config value (names the field) or no usable bag.
    """
    validate_process(cfg)
    out = Path(cfg.out)
    _check_out(out, cfg.overwrite)
    bags = find_bags(cfg.inputs)
    specs = resolve_roads(cfg)
    workers = default_workers(cfg, len(bags))
    t0 = time.perf_counter()

    plans: dict[int, BagPlan] = {}
    skipped: list[dict] = []

    def bad(i, err):
        if not isinstance(err, BagError):
            err = BagError(bags[i], f"{type(err).__name__}: {err}")
        if not cfg.skip_bad_bags:
            raise err
        skipped.append({"bag": bag_name(bags[i]), "path": str(bags[i]), "reason": str(err)})

    def planned(i, res):
        if isinstance(res, Exception):
            bad(i, res)
        else:
            plans[i] = res

    runner = _Runner(workers, len(bags))
    tmp = out.parent / f"{out.name}.tmp-{os.getpid()}"
    try:
        from tqdm import tqdm

        with tqdm(total=len(bags), unit="bag", desc="read", disable=not cfg.progress) as bar:
            def planned_bar(i, res):
                planned(i, res)
                bar.update(1)

            runner.run(plan_bag, [(i, (b, cfg, specs)) for i, b in enumerate(bags)], planned_bar)
        if not plans:
            raise ValueError(f"no usable bag among {len(bags)} (skipped: {[s['reason'] for s in skipped]})")
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        meta = _write(cfg, tmp, plans, skipped, workers, bad, runner)
        meta["seconds"] = round(time.perf_counter() - t0, 3)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        text = format_summary(meta["bags"], meta["skipped"])
        (tmp / "summary.txt").write_text(text + "\n")
        _check_out(out, cfg.overwrite)
        old = None
        if out.exists():
            old = out.parent / f"{out.name}.old-{os.getpid()}"
            out.rename(old)
        tmp.rename(out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        runner.close()
    if verbose:
        print(text)
        print(f"wrote {meta['n_rows']} rows to {out} in {meta['seconds']:.1f} s")
    return meta


def _write(cfg, tmp: Path, plans, skipped, workers, bad, runner) -> dict:
    import torch
    from tensordict import TensorDict

    order = sorted(plans)
    roads, road_ids = [], {}
    for i in order:
        spec = plans[i].road
        key = (spec.waypoints, spec.crossing, spec.half_width)
        if key not in road_ids:
            road_ids[key] = len(roads)
            name = spec.name or Path(spec.waypoints).stem
            fname = f"{len(roads):02d}_{name}.csv"
            save_waypoints(tmp / "waypoints" / fname, load_waypoints(spec.waypoints))
            roads.append({"name": name, "waypoints": f"waypoints/{fname}", "source": str(spec.waypoints),
                          "crossing": spec.crossing, "half_width": spec.half_width, "window": spec.window})
    rows, cols = cfg.image.out_hw
    n = sum(len(plans[i]) for i in order)
    offsets, off = {}, 0
    for i in order:
        offsets[i] = off
        off += len(plans[i])

    def cat(key):
        return np.concatenate([plans[i].columns[key] for i in order])

    bag_id = np.concatenate([np.full(len(plans[i]), k, np.int32) for k, i in enumerate(order)])
    road_id = np.concatenate([np.full(len(plans[i]), road_ids[(plans[i].road.waypoints, plans[i].road.crossing,
                                                                plans[i].road.half_width)], np.int32) for i in order])
    skeleton = TensorDict(
        {
            "pixels": torch.zeros((), dtype=torch.uint8).expand(n, 1, rows, cols),
            "alpha": torch.from_numpy(cat("alpha")),
            "beta": torch.from_numpy(cat("beta")),
            "speed": torch.from_numpy(cat("speed")),
            "action": torch.from_numpy(cat("action")),
            "last_action": torch.from_numpy(cat("last_action")),
            "done": torch.from_numpy(cat("done")),
            "bag_id": torch.from_numpy(bag_id),
            "road_id": torch.from_numpy(road_id),
            "stamp": torch.from_numpy(cat("stamp")),
        },
        batch_size=[n],
    )
    data = skeleton.memmap_like(tmp / "data", num_threads=0)
    for k in KEYS:
        if k != "pixels":
            data[k].copy_(skeleton[k])
    del skeleton
    pixels_file = str(tmp / "data" / "pixels.memmap")
    failed: set[int] = set()

    from tqdm import tqdm

    with tqdm(total=n, unit="frame", desc="decode", disable=not cfg.progress) as pbar:
        def filled(i, res):
            if isinstance(res, Exception):
                bad(i, res)
                failed.add(i)

        jobs = [(i, (plans[i].path, cfg, plans[i].frame, pixels_file, n, offsets[i])) for i in order]
        runner.run(fill_bag, jobs, filled, pbar, serial_kwargs={"progress_queue": runner.q})
    if failed:
        data = _compact(tmp, data, [i for i in order if i not in failed], order, plans)
        order = [i for i in order if i not in failed]
        if not order:
            raise ValueError(f"no usable bag (skipped: {[s['reason'] for s in skipped]})")
    summaries = []
    for k, i in enumerate(order):
        s = dict(plans[i].summary)
        s["bag_id"] = k
        s["road_id"] = road_ids[(plans[i].road.waypoints, plans[i].road.crossing, plans[i].road.half_width)]
        summaries.append(s)
    return {
        "format": "gvfrl-dataset",
        "version": DATASET_VERSION,
        "complete": True,
        "n_rows": int(data.batch_size[0]),
        "n_transitions": int((~data["done"]).sum().item()),
        "rate_hz": cfg.grid.rate_hz,
        "image": {"channels": 1, "height": rows, "width": cols, "dtype": "uint8"},
        "keys": list(KEYS),
        "bags": summaries,
        "skipped": skipped,
        "roads": roads,
        "workers": workers,
        "config": asdict(cfg),
    }


def _compact(tmp: Path, data, keep: list[int], order: list[int], plans) -> object:
    """Rewrite the dataset without the rows of bags that failed in pass 2 (rare path)."""
    import torch

    mask = torch.zeros(data.batch_size[0], dtype=torch.bool)
    off = 0
    kept = set(keep)
    for k, i in enumerate(order):
        if i in kept:
            mask[off:off + len(plans[i])] = True
        off += len(plans[i])
    sub = data[mask]
    remap = {old: new for new, old in enumerate(k for k, i in enumerate(order) if i in kept)}
    sub["bag_id"] = torch.tensor([remap[int(b)] for b in sub["bag_id"].tolist()], dtype=torch.int32)
    sub.memmap(tmp / "data_compact", num_threads=0)
    del data, sub
    shutil.rmtree(tmp / "data")
    (tmp / "data_compact").rename(tmp / "data")
    from tensordict import TensorDict

    return TensorDict.load_memmap(tmp / "data")
