"""``relabel_dataset``: add extra labels to a processed dataset without decoding its images.

``python -m gvfrl.process out=<dataset> relabel=true beta_ahead_m=0.5`` reads the poses,
actions and camera stamps of the dataset's bags again (pass 1 of the pipeline, with the
topics, grid, checks and roads the dataset was processed with, taken from its meta.json and
its own ``waypoints/`` copies), checks that each bag gives back its stored rows exactly
(stamps, alpha, beta, done), and adds the column (``beta_ahead``). Nothing is written until
every bag has been checked; the column file is written first and then the two meta files,
each replaced atomically, so an interrupted relabel leaves the dataset as it was or, between
the two meta files, refused by :func:`gvfrl.data.dataset.open_dataset` with the command that
completes it; a label already there (another distance) is unlisted from meta.json first, so
that no interruption leaves it listed under the old distance.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from .config import ProcessConfig, RoadSpec, validate_process
from .pipeline import find_bags, plan_bag
from .reader import bag_name

__all__ = ["relabel_dataset"]

_CHECKED = ("stamp", "alpha", "beta", "done")


def _stored_config(cfg: ProcessConfig, stored: dict, where: Path) -> ProcessConfig:
    """The dataset's processing config with ``cfg``'s extra labels (and progress)."""
    from omegaconf import OmegaConf
    known = set(ProcessConfig.__dataclass_fields__)
    base = OmegaConf.structured(ProcessConfig)
    try:
        merged = OmegaConf.merge(base, {k: v for k, v in stored.items() if k in known})
        old = OmegaConf.to_object(merged)
    except Exception as err:  # noqa: BLE001 - names the file whatever OmegaConf raises
        raise ValueError(f"relabel: {where}/meta.json: its 'config' does not load as a ProcessConfig "
                         f"({type(err).__name__}: {err})") from None
    return replace(old, beta_ahead_m=cfg.beta_ahead_m, relabel=True, progress=cfg.progress)


def _bad_frames(summary: dict, where: Path) -> dict:
    """The corrupt frames the first processing left out of a bag (``skip_bad_frames``)."""
    n = int(summary.get("bad_frames", 0))
    if n == 0:
        return {}
    listed = summary.get("bad_frame_list", [])
    if len(listed) != n:
        raise ValueError(f"relabel: {where}: bag {summary['bag']} had {n} corrupt frames, of which "
                         f"meta.json lists {len(listed)}; process the bags again with the new label "
                         f"(python -m gvfrl.process ... beta_ahead_m=...)")
    out = {}
    for item in listed:
        m = re.match(r"frame (\d+), (.*)", item)
        if not m:
            raise ValueError(f"relabel: {where}: bag {summary['bag']}: cannot read bad frame entry {item!r}")
        out[int(m.group(1))] = m.group(2)
    return out


def _bag_path(summary: dict, inputs: list, where: Path) -> Path:
    """The bag's recorded path, else the bag of that name among ``inputs``."""
    p = Path(summary["path"])
    if p.exists():
        return p
    for item in inputs:
        try:
            found = {bag_name(b): b for b in find_bags([item])}
        except FileNotFoundError:
            continue
        if summary["bag"] in found:
            return found[summary["bag"]]
    raise FileNotFoundError(f"relabel: {where}: bag {summary['bag']} is not at {p} (its path when "
                            f"processed) nor among inputs={list(inputs)}; run from the folder the "
                            f"dataset was processed in or pass inputs=[<folder holding the bags>]")


def _spec(road: dict, summary: dict, where: Path) -> RoadSpec:
    """The bag's road as processed: its waypoint file where it still is (the dataset's copy is
    rounded to 6 decimals, which a file of more digits would not reproduce exactly), else the
    copy."""
    src = road.get("source")
    wp = src if src and Path(src).is_file() else str(where / road["waypoints"])
    return RoadSpec(pattern=summary["bag"], waypoints=wp, name=road["name"],
                    crossing=bool(road["crossing"]), window=int(road["window"]),
                    half_width=float(road["half_width"]), direction=summary["direction"])


def _write_json(path: Path, content: dict) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".tmp-")
    with os.fdopen(fd, "w") as f:
        json.dump(content, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def relabel_dataset(cfg: ProcessConfig, verbose: bool = True) -> dict:
    """Add the extra labels of ``cfg`` (``beta_ahead_m``) to the dataset ``cfg.out``; returns
    its new meta.json content.

    Raises:
        DatasetError: ``out`` is not a complete dataset; ValueError: no extra label asked for,
        or a bag that no longer gives its stored rows (names the bag and the field);
        FileNotFoundError: a bag not found; BagError: an unreadable bag.
    """
    import torch
    from tensordict import TensorDict
    from tqdm import tqdm

    from ..data.dataset import open_dataset
    from .build import extra_keys

    validate_process(cfg)
    keys = extra_keys(cfg)
    if not keys:
        raise ValueError("relabel=true adds extra labels, and none is asked for: set beta_ahead_m=<m> (> 0)")
    out = Path(cfg.out)
    td, meta = open_dataset(out)
    pcfg = _stored_config(cfg, meta.get("config", {}), out)
    roads = meta["roads"]
    bag_id = td["bag_id"].numpy()
    stored = {k: td[k].numpy() for k in _CHECKED}
    column = {k: np.full(len(bag_id), np.nan, np.float32) for k in keys}
    start = 0
    for k, summary in enumerate(tqdm(meta["bags"], unit="bag", desc="relabel", disable=not cfg.progress)):
        n = int(summary["rows"])
        rows = slice(start, start + n)
        if not np.all(bag_id[rows] == k):
            raise ValueError(f"relabel: {out}: rows {start}..{start + n - 1} are not all bag {k} "
                             f"({summary['bag']}); the dataset's bag_id and meta.json disagree")
        path = _bag_path(summary, [*cfg.inputs, *pcfg.inputs], out)
        spec = _spec(roads[int(summary["road_id"])], summary, out)
        plan = plan_bag(path, pcfg, [spec], _bad_frames(summary, out))
        if len(plan) != n:
            raise ValueError(f"relabel: {out}: bag {summary['bag']} ({path}) now gives {len(plan)} rows, "
                             f"the dataset holds {n}: not the bag it was processed from")
        for key in _CHECKED:
            if not np.array_equal(plan.columns[key], stored[key][rows]):
                bad = int(np.flatnonzero(plan.columns[key] != stored[key][rows])[0])
                raise ValueError(f"relabel: {out}: bag {summary['bag']} ({path}) gives another {key!r} "
                                 f"at its row {bad} ({plan.columns[key][bad]} vs stored "
                                 f"{stored[key][start + bad]}): not the bag or settings it was processed with")
        for key in keys:
            column[key][rows] = plan.columns[key]
        start += n
    if start != len(bag_id):
        raise ValueError(f"relabel: {out}: meta.json's bags hold {start} rows, the data {len(bag_id)}")
    data = out / "data"
    if any(k in meta["keys"] for k in keys):  # a label replaced: unlist it first, so that an
        # interruption below leaves a dataset open_dataset refuses, not one with a wrong distance
        _write_json(out / "meta.json", {**meta, "keys": [k for k in meta["keys"] if k not in keys],
                                        "config": {**meta.get("config", {}), "beta_ahead_m": 0.0}})
    with tempfile.TemporaryDirectory(dir=out, prefix=".relabel-") as tmp:
        new = TensorDict({k: torch.from_numpy(v) for k, v in column.items()}, batch_size=[len(bag_id)])
        new.memmap(prefix=tmp)
        entries = json.loads((Path(tmp) / "meta.json").read_text())
        for key in keys:
            os.replace(Path(tmp) / f"{key}.memmap", data / f"{key}.memmap")
    td_meta = json.loads((data / "meta.json").read_text())
    td_meta.update({key: entries[key] for key in keys})
    _write_json(data / "meta.json", td_meta)
    meta["keys"] = list(dict.fromkeys([*meta["keys"], *keys]))
    meta.setdefault("config", {})["beta_ahead_m"] = float(cfg.beta_ahead_m)
    meta["relabeled"] = {"beta_ahead_m": float(cfg.beta_ahead_m), "config": asdict(cfg)}
    _write_json(out / "meta.json", meta)
    check, _ = open_dataset(out)
    for key in keys:
        if not np.array_equal(check[key].numpy(), column[key]):
            raise RuntimeError(f"relabel: {out}: the written {key!r} does not read back")
    if verbose:
        print(f"relabel: added {', '.join(keys)} (beta_ahead_m = {cfg.beta_ahead_m} m) to the "
              f"{len(bag_id)} rows of {out}")
    return meta
