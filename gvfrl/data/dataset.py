"""Opening the processed dataset written by ``python -m gvfrl.process``.

Layout and keys: ``docs/conventions.md`` ("The processed dataset"). :func:`open_dataset`
checks what it opens and says clearly what is wrong (missing folder, an incomplete or
interrupted write, a missing key, a wrong dtype or shape).
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["open_dataset", "labelled_beta_ahead_m", "DatasetError", "EXPECTED", "OPTIONAL"]


class DatasetError(Exception):
    """The folder is not a complete, well-formed processed dataset."""


#: key -> (torch dtype name, trailing shape; None = taken from meta's image size)
EXPECTED = {
    "pixels": ("uint8", None),
    "alpha": ("float32", ()),
    "beta": ("float32", ()),
    "speed": ("float32", ()),
    "action": ("float32", (2,)),
    "last_action": ("float32", (2,)),
    "done": ("bool", ()),
    "bag_id": ("int32", ()),
    "road_id": ("int32", ()),
    "stamp": ("float64", ()),
}

#: keys a dataset holds when processed with them (``python -m gvfrl.process beta_ahead_m=...``)
OPTIONAL = {
    "beta_ahead": ("float32", ()),
}


def labelled_beta_ahead_m(path) -> float:
    """The distance (m) of the ``beta_ahead`` label of the processed dataset at ``path`` (its
    meta.json's ``config.beta_ahead_m``); 0.0 when it has none."""
    meta = json.loads((Path(path) / "meta.json").read_text())
    return float(meta.get("config", {}).get("beta_ahead_m", 0.0))


def open_dataset(path):
    """Open a processed dataset: ``(TensorDict of MemoryMappedTensors, batch [N], meta dict)``.

    Args:
        path: the dataset folder (holding ``meta.json``, ``data/`` and ``waypoints/``).

    Raises:
        DatasetError: not a folder, no/incomplete meta.json (e.g. an interrupted
            ``<out>.tmp-<pid>`` folder), a missing key, a wrong dtype/shape, or row counts
            that disagree with meta.json.
    """
    from tensordict import TensorDict

    p = Path(path)
    if not p.is_dir():
        raise DatasetError(f"dataset {p}: no such folder (run `python -m gvfrl.process out={p}`)")
    meta_file = p / "meta.json"
    if not meta_file.is_file():
        raise DatasetError(f"dataset {p}: no meta.json; an interrupted or partial write?")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"dataset {p}: meta.json is not valid JSON ({err})") from None
    if meta.get("format") != "gvfrl-dataset" or not meta.get("complete"):
        raise DatasetError(f"dataset {p}: meta.json does not mark a complete gvfrl dataset")
    if not (p / "data" / "meta.json").is_file():
        raise DatasetError(f"dataset {p}: no data/ TensorDict")
    try:
        td = TensorDict.load_memmap(p / "data")
    except Exception as err:  # tensordict raises several types for damaged folders
        raise DatasetError(f"dataset {p}: cannot load data/ ({type(err).__name__}: {err})") from err
    n = int(meta.get("n_rows", -1))
    if td.batch_size != (n,):
        raise DatasetError(f"dataset {p}: data has batch size {tuple(td.batch_size)}, meta.json says {n} rows")
    img = meta.get("image", {})
    for key, (dtype, shape) in {**EXPECTED, **OPTIONAL}.items():
        if key not in td.keys():
            if key in OPTIONAL:
                continue
            raise DatasetError(f"dataset {p}: key {key!r} missing")
        t = td[key]
        if str(t.dtype) != f"torch.{dtype}":
            raise DatasetError(f"dataset {p}: key {key!r} has dtype {t.dtype}, expected torch.{dtype}")
        want = (img.get("channels", 1), img.get("height"), img.get("width")) if shape is None else shape
        if tuple(t.shape[1:]) != tuple(want):
            raise DatasetError(f"dataset {p}: key {key!r} has shape {tuple(t.shape)}, expected (N, *{want})")
    unlisted = [k for k in OPTIONAL if k in td.keys() and k not in meta.get("keys", [])]
    if unlisted:
        raise DatasetError(f"dataset {p}: data/ holds {unlisted}, which meta.json does not list (an "
                           f"interrupted relabel?); run `python -m gvfrl.process out={p} relabel=true "
                           f"beta_ahead_m=<m>` again")
    return td, meta
