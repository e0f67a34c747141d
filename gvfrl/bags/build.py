"""``build_dataset``: run the two-pass pipeline over all bags and write the dataset atomically.

The dataset layout is the one of ``docs/conventions.md`` ("The processed dataset"). Writing
happens in ``<out>.tmp-<pid>``; the folder is renamed to ``<out>`` only when complete (and an
existing ``<out>`` is replaced only with ``overwrite=True``). Any exception removes the
temporary folder; a killed process leaves only a ``*.tmp-<pid>`` folder, which
:func:`gvfrl.data.dataset.open_dataset` refuses (no ``complete`` flag in its meta.json) and
which the next run for the same ``<out>`` removes once that process no longer exists
(:func:`remove_leftovers`).

The rows are laid out once the bags are planned; when pass 2 changes the set of rows (a bag
failing with ``skip_bad_bags``, corrupt frames left out with ``skip_bad_frames``: those bags
are planned again without them) the rows are laid out anew and the unchanged bags' pixels are
copied over, the changed bags decoded again (a rare path).
"""

from __future__ import annotations

import concurrent.futures as cf
import glob
import json
import multiprocessing as mp
import os
import queue
import shutil
import socket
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

__all__ = ["build_dataset", "format_summary", "remove_leftovers", "DATASET_VERSION", "KEYS"]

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
    cols = ["bag", "road", "direction", "frames", "rows", "duration_s", "gaps", "dropped_frames", "bad_frames",
            "bad_values", "segments", "pose_rate_hz"]
    bags = [dict(b, bad_values=sum(b.get(k, 0) for k in _BAD_VALUES)) for b in bags]
    table = [cols] + [[str(b.get(c, "")) for c in cols] for b in bags]
    if bags:
        total = {c: str(sum(b.get(c, 0) for b in bags)) for c in cols[3:-1]}
        total["duration_s"] = f"{sum(b['duration_s'] for b in bags):.1f}"
        table.append(["TOTAL", "", ""] + [total[c] for c in cols[3:-1]] + [""])
    w = [max(len(r[i]) for r in table) for i in range(len(cols))]
    lines = ["  ".join(v.ljust(w[i]) for i, v in enumerate(r)) for r in table]
    for s in skipped:
        lines.append(f"SKIPPED {s['bag']}: {s['reason']}")
    return "\n".join(lines)


_BAD_VALUES = ("bad_poses", "pose_jumps", "bad_actions", "bad_imu")


def _pid_running(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine and is not a zombie."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rpartition(")")[2].split()[:1] != ["Z"]


def remove_leftovers(out: Path) -> list[Path]:
    """Remove the ``<out>.tmp-<pid>`` folders that killed runs left, and their ``<out>.old-<pid>``
    folders where ``<out>`` exists: only those whose process no longer runs on this machine
    (a folder written by another host, per its ``owner.json``, is left alone). Returns them."""
    removed = []
    for p in sorted(out.parent.glob(f"{glob.escape(out.name)}.*-*")):
        kind, _, pid = p.name[len(out.name) + 1:].partition("-")
        if kind not in ("tmp", "old") or not pid.isdigit() or int(pid) == os.getpid() or not p.is_dir():
            continue
        if kind == "old" and not out.exists():
            continue  # the previous dataset, moved aside by a run killed before its rename
        try:
            host = json.loads((p / "owner.json").read_text()).get("host")
        except (OSError, ValueError, AttributeError):
            host = None
        if (host is not None and host != socket.gethostname()) or _pid_running(int(pid)):
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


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
    for p in remove_leftovers(out):
        print(f"gvfrl.process: removed {p}, left by a run that no longer exists")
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
        (tmp / "owner.json").write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
        meta = _write(cfg, tmp, plans, skipped, workers, bad, runner, specs)
        meta["seconds"] = round(time.perf_counter() - t0, 3)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        text = format_summary(meta["bags"], meta["skipped"])
        (tmp / "summary.txt").write_text(text + "\n")
        _check_out(out, cfg.overwrite)
        (tmp / "owner.json").unlink()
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


def extra_keys(cfg: ProcessConfig) -> tuple[str, ...]:
    """The optional keys (:data:`gvfrl.data.dataset.OPTIONAL`) ``cfg`` writes."""
    return ("beta_ahead",) if cfg.beta_ahead_m > 0 else ()


def _road_key(spec) -> tuple:
    return (spec.waypoints, spec.crossing, spec.half_width)


def _allocate(folder: Path, plans, live: list[int], road_ids: dict, cfg) -> tuple[str, dict]:
    """The memory-mapped TensorDict of the rows of the bags ``live`` (in that order, bag_id =
    position) in ``folder``, pixels zero (sparse); returns (pixels file, row offset per bag)."""
    import torch
    from tensordict import TensorDict

    rows, cols = cfg.image.out_hw
    n = sum(len(plans[i]) for i in live)
    offsets, off = {}, 0
    for i in live:
        offsets[i] = off
        off += len(plans[i])

    def cat(key):
        return np.concatenate([plans[i].columns[key] for i in live])

    bag_id = np.concatenate([np.full(len(plans[i]), k, np.int32) for k, i in enumerate(live)])
    road_id = np.concatenate([np.full(len(plans[i]), road_ids[_road_key(plans[i].road)], np.int32) for i in live])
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
            **{k: torch.from_numpy(cat(k)) for k in extra_keys(cfg)},
        },
        batch_size=[n],
    )
    data = skeleton.memmap_like(folder, num_threads=0)
    for k in (*KEYS, *extra_keys(cfg)):
        if k != "pixels":
            data[k].copy_(skeleton[k])
    del skeleton, data
    return str(folder / "pixels.memmap"), offsets


def _copy_pixels(src: tuple, dst: tuple, bags, plans, shape, block: int = 4096) -> None:
    """Copy the pixel rows of the unchanged ``bags`` from one layout's pixels file to another's;
    a layout is (pixels file, row offset per bag, rows)."""
    a = np.memmap(src[0], dtype=np.uint8, mode="r", shape=(src[2], 1, *shape))
    b = np.memmap(dst[0], dtype=np.uint8, mode="r+", shape=(dst[2], 1, *shape))
    src_off, dst_off = src[1], dst[1]
    for i in bags:
        for r in range(0, len(plans[i]), block):
            m = min(block, len(plans[i]) - r)
            b[dst_off[i] + r:dst_off[i] + r + m] = a[src_off[i] + r:src_off[i] + r + m]
    b.flush()
    del a, b


def _write(cfg, tmp: Path, plans, skipped, workers, bad, runner, specs) -> dict:
    from tqdm import tqdm

    order = sorted(plans)
    roads, road_ids = [], {}
    for i in order:
        spec = plans[i].road
        if _road_key(spec) not in road_ids:
            road_ids[_road_key(spec)] = len(roads)
            name = spec.name or Path(spec.waypoints).stem
            fname = f"{len(roads):02d}_{name}.csv"
            save_waypoints(tmp / "waypoints" / fname, load_waypoints(spec.waypoints))
            roads.append({"name": name, "waypoints": f"waypoints/{fname}", "source": str(spec.waypoints),
                          "crossing": spec.crossing, "half_width": spec.half_width, "window": spec.window})
    shape = cfg.image.out_hw
    failed: set[int] = set()
    bad_frames = {i: {} for i in order}
    todo, prev, live, attempt = list(order), None, list(order), 0
    while True:
        folder = tmp / f"data.{attempt}"
        pixels_file, offsets = _allocate(folder, plans, live, road_ids, cfg)
        n = sum(len(plans[i]) for i in live)
        if prev is not None:
            _copy_pixels(prev[1:], (pixels_file, offsets, n), [i for i in live if i not in todo], plans, shape)
            shutil.rmtree(prev[0])
        found: dict[int, dict] = {}

        def filled(i, res):
            if isinstance(res, Exception):
                bad(i, res)
                failed.add(i)
            elif res[1]:
                found[i] = res[1]

        with tqdm(total=sum(len(plans[i]) for i in todo), unit="frame", desc="decode" if attempt == 0 else "re-decode",
                  disable=not cfg.progress) as pbar:
            jobs = [(i, (plans[i].path, cfg, plans[i].frame, pixels_file, n, offsets[i])) for i in todo]
            runner.run(fill_bag, jobs, filled, pbar, serial_kwargs={"progress_queue": runner.q})
        prev = (folder, pixels_file, offsets, n)
        todo = []
        for i, frames in sorted(found.items()):  # corrupt frames left out: plan the bag again
            bad_frames[i].update(frames)
            try:
                plans[i] = plan_bag(plans[i].path, cfg, specs, bad_frames[i])
                todo.append(i)
            except BagError as err:
                bad(i, err)
                failed.add(i)
        if not todo and not failed.intersection(live):
            break
        live = [i for i in live if i not in failed]
        if not live:
            raise ValueError(f"no usable bag (skipped: {[s['reason'] for s in skipped]})")
        attempt += 1
    folder.rename(tmp / "data")
    summaries = []
    for k, i in enumerate(live):
        s = dict(plans[i].summary)
        s["bag_id"] = k
        s["road_id"] = road_ids[_road_key(plans[i].road)]
        summaries.append(s)
    return {
        "format": "gvfrl-dataset",
        "version": DATASET_VERSION,
        "complete": True,
        "n_rows": int(n),
        "n_transitions": int(sum((~plans[i].columns["done"]).sum() for i in live)),
        "rate_hz": cfg.grid.rate_hz,
        "image": {"channels": 1, "height": shape[0], "width": shape[1], "dtype": "uint8"},
        "keys": [*KEYS, *extra_keys(cfg)],
        "bags": summaries,
        "skipped": skipped,
        "roads": roads,
        "workers": workers,
        "config": asdict(cfg),
    }
