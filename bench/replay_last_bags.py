"""What the offline GVF replay holds when training ends: the share of each bag among its items.

The GVF trainer streams the dataset into a FIFO replay (Algorithm 2), bag after bag in the
order :class:`gvfrl.gvf.feeders.OfflineFeeder` draws from the training seed, and pushes
``data_passes`` passes in all. With a capacity below one pass (``results``: 50,000 items
against 143,820 for the 2 h skyline dataset with the flip), the last updates sample only the
last bags pushed. One JSON line per seed (docs/results_readable.md, section 10):

    python bench/replay_last_bags.py outputs/skyline/dataset --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

from gvfrl.data.dataset import open_dataset
from gvfrl.gvf.feeders import OfflineFeeder


def held_at_end(feeder: OfflineFeeder, capacity: int, data_passes: float) -> Counter:
    """Items per bag id among the last ``capacity`` of ``data_passes * n_items`` pushes (the
    trainer rounds its pushes up to whole chunks: 244,556 against 244,494 for the skyline data,
    a difference of under a chunk per bag boundary that this count ignores)."""
    end = data_passes * feeder.n_items
    start, held, pos, epoch = max(end - capacity, 0.0), Counter(), 0, 0
    while pos < end:
        for b in feeder.bag_order(epoch):
            size = feeder.bag_items(b)
            overlap = min(pos + size, end) - max(pos, start)
            if overlap > 0:
                held[b] += int(round(overlap))
            pos += size
            if pos >= end:
                break
        epoch += 1
    return held


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--capacity", type=int, default=50_000, help="algo.gvf.capacity (items)")
    ap.add_argument("--data-passes", type=float, default=1.7, help="algo.gvf.data_passes")
    ap.add_argument("--no-flip", action="store_true")
    a = ap.parse_args(argv)
    data, meta = open_dataset(a.dataset)
    names = [b["bag"] for b in meta["bags"]]
    for seed in a.seeds:
        f = OfflineFeeder(data, seed=seed, flip=not a.no_flip)
        held = held_at_end(f, a.capacity, a.data_passes)
        total = sum(held.values())
        print(json.dumps({"seed": seed, "capacity": a.capacity, "items_per_pass": f.n_items,
                          "bags": len(names), "bags_held": len(held),
                          "share": {names[b]: round(v / total, 3) for b, v in held.most_common()}}))


if __name__ == "__main__":
    main()
