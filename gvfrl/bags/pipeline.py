"""Bags -> processed dataset: two passes over each bag, one worker process per bag.

1. *plan* (:func:`plan_bag`): read every stream but the image data, synchronize on the grid
   (:mod:`gvfrl.bags.sync`), label with the bag's road (:mod:`gvfrl.bags.labels`). Returns the
   rows' low-dimensional columns and the camera frame index of every row.
2. The main process allocates the memory-mapped TensorDict for all rows (sparse files, no
   image in memory) inside ``<out>.tmp-<pid>``.
3. *fill* (:func:`fill_bag`): decode exactly the planned frames of one bag and write them at
   the bag's row offset, straight into ``pixels.memmap``.
4. ``meta.json`` and ``summary.txt`` are written and the folder is renamed to ``<out>``: a
   dataset folder exists only once complete.

Workers are spawned (``ProcessPoolExecutor`` with the spawn context) and report progress
through a queue for the tqdm bar. This module does not import torch (cheap workers).
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ProcessConfig, RoadSpec
from .errors import BagError
from .images import FrameError, decode_compressed, image_msg_to_gray
from .integrity import check_streams
from .labels import beta_ahead, driving_direction, load_roads_file, match_road, project_poses, road_from_spec
from .reader import bag_name, iter_frames, read_streams
from .sync import NoOverlap, synchronize

__all__ = ["BagPlan", "find_bags", "resolve_roads", "plan_bag", "fill_bag", "decode_frame"]


def find_bags(inputs) -> list[Path]:
    """Bag paths from files, ROS2 bag folders (with ``metadata.yaml``), folders of bags, globs.

    Sorted, duplicates removed; FileNotFoundError names an input that matches nothing.
    """
    out: list[Path] = []
    for item in inputs:
        matches = sorted(glob.glob(str(item))) or ([item] if Path(item).exists() else [])
        if not matches:
            raise FileNotFoundError(f"inputs: {item!r} matches no bag file or folder")
        for m in map(Path, matches):
            if m.is_dir() and not (m / "metadata.yaml").exists():
                found = sorted(m.glob("*.bag")) + sorted(d for d in m.iterdir() if (d / "metadata.yaml").exists())
                if not found and len(matches) == 1:
                    raise FileNotFoundError(f"inputs: folder {m} holds no .bag files or ROS2 bag folders")
                out.extend(found)
            elif m.suffix == ".bag" or (m / "metadata.yaml").exists():
                out.append(m)
            elif len(matches) == 1:
                raise FileNotFoundError(f"inputs: {m} is neither a .bag file nor a ROS2 bag folder")
    seen, uniq = set(), []
    for p in out:
        if p.resolve() not in seen:
            seen.add(p.resolve())
            uniq.append(p)
    return sorted(uniq, key=lambda p: bag_name(p))


def resolve_roads(cfg: ProcessConfig) -> list[RoadSpec]:
    """Inline ``roads`` first, then those of ``roads_file`` (paths resolved). With neither,
    the ``roads.yaml`` files found in the input folders (or next to input bag files)."""
    specs = list(cfg.roads)
    if cfg.roads_file:
        specs += load_roads_file(cfg.roads_file)
    if not specs:
        seen = set()
        for item in cfg.inputs:
            for m in map(Path, sorted(glob.glob(str(item))) or [item]):
                folder = m if m.is_dir() and not (m / "metadata.yaml").exists() else m.parent
                f = (folder / "roads.yaml").resolve()
                if f.is_file() and f not in seen:
                    seen.add(f)
                    specs += load_roads_file(f)
    if not specs:
        raise ValueError("config: no roads given (set roads: [...] or roads_file: <file>, or put a roads.yaml "
                         "in the bag folder)")
    return specs


@dataclass
class BagPlan:
    """The planned rows of one bag (arrays over its rows) and its summary entry."""

    path: str
    name: str
    start_ns: int
    road: RoadSpec
    direction: str
    columns: dict = field(default_factory=dict)
    frame: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    summary: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame)


def decode_frame(msg, camera_type: str, cfg) -> np.ndarray:
    """One camera message -> (rows, cols) uint8 policy image, checked (:mod:`gvfrl.bags.images`):
    FrameError on a corrupt frame, ValueError on a frame of another size."""
    try:
        if camera_type.endswith("CompressedImage"):
            return decode_compressed(np.asarray(msg.data, dtype=np.uint8), cfg)
        return image_msg_to_gray(msg, cfg)
    except ValueError:
        raise
    except Exception as err:  # noqa: BLE001 - a decoder failing on odd data is a bad frame
        raise FrameError(f"cannot decode ({type(err).__name__}: {err})") from None


def plan_bag(path, cfg: ProcessConfig, specs: list[RoadSpec], bad_frames: dict | None = None) -> BagPlan:
    """Pass 1 on one bag: streams -> value checks -> grid rows with labels (no image decoding
    but one check).

    ``bad_frames``: camera frame index -> reason, frames pass 2 found corrupt (with
    ``skip_bad_frames``): left out like dropped frames (the segment splits there).

    Raises:
        BagError: unreadable bag, missing topic, wrong type, decreasing stamps, a bad pose,
            action or IMU value (unless ``skip_bad_frames``), no overlap of localization and
            camera, no matching road, a first frame of the wrong size (or corrupt, unless
            ``skip_bad_frames``).
    """
    path = Path(path)
    name = bag_name(path)
    try:
        spec = match_road(name, specs)
    except KeyError as err:
        raise BagError(path, str(err.args[0])) from None
    try:
        road = road_from_spec(spec)
    except (OSError, ValueError) as err:
        raise BagError(path, f"road {spec.pattern!r}: {err}") from None
    s, checks = check_streams(read_streams(path, cfg.bags), cfg)
    bad_frames = dict(bad_frames or {})
    cam_idx = np.setdiff1d(np.arange(len(s.camera_t)), np.fromiter(bad_frames, np.int64, len(bad_frames)))
    if len(cam_idx) == 0:
        raise BagError(path, f"all {len(s.camera_t)} camera frames are corrupt", topic=cfg.bags.camera.topic)
    try:
        sync = synchronize(s.camera_t[cam_idx], s.pose, s.action, cfg.grid, pose_breaks=checks.breaks)
        sync.frame = cam_idx[sync.frame]
    except NoOverlap as err:
        raise BagError(path, str(err), topic=f"{cfg.bags.pose.topic} / {cfg.bags.camera.topic}",
                       time=float(max(s.pose[0, 0], s.camera_t[0]))) from None
    if len(sync) == 0:
        raise BagError(path, f"no synchronized rows (grid steps {sync.grid_steps}, pose gaps {sync.gaps}, "
                       f"dropped frames {sync.dropped_frames}, stale actions {sync.stale_action_steps})")
    # the first used frame must decode to the configured size (fails early, names the time)
    for f, t, msg in iter_frames(path, cfg.bags, sync.frame[:1]):
        try:
            decode_frame(msg, s.camera_type, cfg.image)
        except FrameError as err:
            if not cfg.skip_bad_frames:  # else pass 2 finds it and the bag is planned again
                raise BagError(path, f"camera frame {f}: {err}", topic=cfg.bags.camera.topic, time=t) from None
        except ValueError as err:
            raise BagError(path, f"camera frame {f}: {err}", topic=cfg.bags.camera.topic, time=t) from None
    direction = {"ccw": "forward", "cw": "reverse"}.get(spec.direction, spec.direction)
    if direction not in ("auto", "forward", "reverse"):
        raise BagError(path, f"road direction {spec.direction!r} must be auto, forward (ccw) or "
                       "reverse (cw)")
    if direction == "auto":
        direction = driving_direction(road, sync.x, sync.y, sync.yaw)
    if direction == "reverse":
        road = road.reversed()
    alpha, beta, _, arc = project_poses(road, sync.x, sync.y, sync.yaw, sync.segment, window=spec.window)
    n = len(sync)
    columns = {
        "alpha": alpha.astype(np.float32),
        "beta": beta.astype(np.float32),
        **({"beta_ahead": beta_ahead(road, arc, sync.yaw, cfg.beta_ahead_m)} if cfg.beta_ahead_m > 0 else {}),
        "speed": sync.speed.astype(np.float32),
        "action": sync.action.astype(np.float32),
        "last_action": sync.last_action.astype(np.float32),
        "done": sync.done.astype(bool),
        "stamp": sync.stamp.astype(np.float64),
    }
    pose_t = s.pose[:, 0]
    summary = {
        "bag": name,
        "path": str(path),
        "road": road.name,
        "direction": direction,
        "frames": int(len(s.camera_t)),
        "rows": int(n),
        "duration_s": round(float(s.duration_s), 3),
        "grid_steps": int(sync.grid_steps),
        "gaps": int(sync.gaps),
        "dropped_frames": int(sync.dropped_frames),
        "stale_action_steps": int(sync.stale_action_steps),
        "segments": int(sync.segments),
        "short_segments": int(sync.short_segments),
        "pose_msgs": int(len(pose_t)),
        "pose_rate_hz": round(float((len(pose_t) - 1) / max(pose_t[-1] - pose_t[0], 1e-9)), 3),
        "action_msgs": int(len(s.action)),
        "imu_msgs": int(len(s.imu_t)),
        "bad_frames": len(bad_frames),
        **checks.counts(),
        "bad_frame_list": [f"frame {f}, {why}" for f, why in sorted(bad_frames.items())[:20]],
        "start_ns": int(s.start_ns),
    }
    return BagPlan(str(path), name, s.start_ns, spec, direction, columns, sync.frame.astype(np.int64), summary)


def fill_bag(path, cfg: ProcessConfig, frame: np.ndarray, pixels_file: str, n_total: int, offset: int,
             progress_queue=None, report_every: int = 50) -> tuple[int, dict]:
    """Pass 2 on one bag: decode the planned ``frame`` indices and write rows
    ``offset .. offset + len(frame)`` of ``pixels_file`` ((n_total, 1, rows, cols) uint8).

    A frame used by several rows is decoded once. Progress (rows) goes to ``progress_queue``
    or, in a worker, to the queue given to :func:`worker_env`. Returns ``(rows written,
    bad frames)``: with ``skip_bad_frames`` the frames that failed their check (index ->
    reason; their rows are left unwritten and the bag must be planned again without them),
    else a bad frame raises BagError naming the bag, topic, time and frame.
    """
    if progress_queue is None:
        progress_queue = _PROGRESS_QUEUE
    rows, cols = cfg.image.out_hw
    pix = np.memmap(pixels_file, dtype=np.uint8, mode="r+", shape=(n_total, 1, rows, cols))
    pos = {}
    for r, f in enumerate(frame.tolist()):
        pos.setdefault(f, []).append(r)
    camera_type = "sensor_msgs/msg/" + cfg.bags.camera.msgtype.split("/")[-1]
    done = pending = 0
    bad = {}
    for f, t, msg in iter_frames(path, cfg.bags, frame):
        try:
            img = decode_frame(msg, camera_type, cfg.image)
        except ValueError as err:
            if not cfg.skip_bad_frames:
                raise BagError(path, f"camera frame {f}: {err}", topic=cfg.bags.camera.topic, time=t) from None
            bad[f] = f"t={t:.3f} s: {err}"
            done += len(pos[f])
            continue
        for r in pos[f]:
            pix[offset + r, 0] = img
        done += len(pos[f])
        pending += len(pos[f])
        if progress_queue is not None and pending >= report_every:
            progress_queue.put(pending)
            pending = 0
    if progress_queue is not None and pending:
        progress_queue.put(pending)
    pix.flush()
    del pix
    if done != len(frame):
        raise BagError(path, f"camera topic yielded {done} of {len(frame)} planned frames", topic=cfg.bags.camera.topic)
    return done, bad


def default_workers(cfg: ProcessConfig, n_bags: int) -> int:
    """``cfg.workers`` or min(2, n_bags), at least 1."""
    return max(1, cfg.workers or min(2, n_bags))


_PROGRESS_QUEUE = None


def worker_env(progress_queue=None) -> None:
    """Per-worker set-up: one OpenCV thread per process (parallelism is across bags) and the
    progress queue (inherited at spawn time) that :func:`fill_bag` reports to."""
    import cv2

    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = progress_queue
    cv2.setNumThreads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
