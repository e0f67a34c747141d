"""A synthetic stand-in for the processed dataset (tests and benchmarks).

Same keys, dtypes and shapes as docs/conventions.md ("The processed dataset"); the content
is random: a random-walk action sequence per bag (so ``last_action[t] = action[t-1]`` inside
a segment and ``= action[t]`` on a segment's first row), random images, alpha in [-1, 1],
beta in [-pi/2, pi/2], and ``done`` on the last row of every bag.
"""

from __future__ import annotations

import math
import os

import torch
from tensordict import TensorDict

__all__ = ["make_synthetic_dataset"]


def make_synthetic_dataset(
    n_rows: int,
    height: int = 60,
    width: int = 120,
    *,
    n_bags: int = 3,
    seed: int = 0,
    path: str | os.PathLike | None = None,
) -> TensorDict:
    """A random dataset of ``n_rows`` rows in ``n_bags`` contiguous bags.

    Args:
        n_rows: number of 10 Hz rows N.
        height, width: image size.
        n_bags: number of bags (each one segment).
        seed: RNG seed.
        path: if given, the TensorDict is memory-mapped there (``td.memmap(path)``) and the
            memory-mapped copy is returned.
    """
    if n_bags < 1 or n_rows < 2 * n_bags:
        raise ValueError(f"make_synthetic_dataset: need n_rows >= 2 * n_bags, got {n_rows} rows, {n_bags} bags")
    g = torch.Generator().manual_seed(seed)
    bag_id = torch.div(torch.arange(n_rows) * n_bags, n_rows, rounding_mode="floor").to(torch.int32)
    first = torch.ones(n_rows, dtype=torch.bool)
    first[1:] = bag_id[1:] != bag_id[:-1]
    done = torch.zeros(n_rows, dtype=torch.bool)
    done[:-1] = bag_id[1:] != bag_id[:-1]
    done[-1] = True
    steer = (torch.rand(n_rows, generator=g) - 0.5) * math.pi * 0.8
    speed_cmd = 0.2 + 0.3 * torch.rand(n_rows, generator=g)
    action = torch.stack([steer, speed_cmd], -1)
    last_action = torch.where(first[:, None], action, torch.roll(action, 1, 0))
    td = TensorDict(
        {
            "pixels": torch.randint(0, 256, (n_rows, 1, height, width), dtype=torch.uint8, generator=g),
            "alpha": torch.rand(n_rows, generator=g) * 2 - 1,
            "beta": (torch.rand(n_rows, generator=g) - 0.5) * math.pi,
            "speed": 0.5 * torch.rand(n_rows, generator=g),
            "action": action,
            "last_action": last_action,
            "done": done,
            "bag_id": bag_id,
            "road_id": bag_id % 2,
            "stamp": (torch.arange(n_rows) - torch.searchsorted(bag_id, bag_id, right=False)).double() * 0.1,
        },
        batch_size=[n_rows],
    )
    if path is not None:
        td = td.memmap(os.fspath(path))
    return td


def write_synthetic_dataset_folder(folder: str | os.PathLike, n_rows: int, height: int = 60, width: int = 120,
                                   *, n_bags: int = 3, seed: int = 0):
    """A dataset folder that :func:`gvfrl.data.dataset.open_dataset` (and so the train app)
    accepts: ``meta.json`` marked complete and the rows of :func:`make_synthetic_dataset` in
    ``data/``. For tests and benchmarks of the training apps; returns the folder."""
    import json
    from pathlib import Path
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    make_synthetic_dataset(n_rows, height, width, n_bags=n_bags, seed=seed, path=folder / "data")
    meta = {"format": "gvfrl-dataset", "complete": True, "n_rows": n_rows, "synthetic": True,
            "image": {"channels": 1, "height": height, "width": width}}
    (folder / "meta.json").write_text(json.dumps(meta))
    return folder
