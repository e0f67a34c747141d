"""Collecting bags from the simulated Jackal (``python -m gvfrl.collect``).

For every chosen training road and direction the random-walk controller (appendix eqs. 9-12)
drives the simulated Jackal and every stream is written to a real ROS1/ROS2 bag:

* camera: the full-HD sensor frame, JPEG-encoded (``jpeg_quality``) at ``camera_rate_hz``,
  header stamp = capture time, bag time a few ms later;
* localization: AMCL-like, at irregular times with mean rate ``localization.rate_hz`` (< 10 Hz):
  the true pose (interpolated between 10 Hz states) plus a repeatable error (a smooth random
  field over the map, std ``bias_std``, the same in the expert's waypoint recording) and small
  white jitter;
* IMU: yaw rate and forward acceleration at ``imu_rate_hz``;
* action: [steer rad, target speed m/s] at 10 Hz, the command applied until the next one.

Each (road, direction) gets one bag on the road's own carpet of ``seconds_per_bag`` and one on
the test roads' carpet sized so that ``test_carpet_fraction`` of all data is on it. The
controller steers by the *localized* pose (as on the robot) and follows the expert's centre
waypoints (:mod:`gvfrl.bags.expert`), written to ``<out>/waypoints/<road>.csv`` with
``<out>/roads.yaml`` mapping bag names to them (the processor's ``roads_file``). With
``truth`` the simulator's true pose, alpha, beta and speed at every 10 Hz step go to
``<bag name>.truth.npz`` (and the direct policy renders with ``truth_images``).
"""

from __future__ import annotations

import heapq
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from .config import CollectConfig, LocalizationNoiseConfig, RoadSpec, validate_collect
from .expert import expert_waypoints
from gvfrl.sim.road import Road

from .labels import initial_index, save_roads_file, save_waypoints
from .writer import BagWriter, bag_path_for

__all__ = ["BagJob", "plan_jobs", "LocalizationError", "collect_bag", "collect"]

NS = 1_000_000_000
T0_NS = 1_700_000_000 * NS  # bags start at a fixed epoch (reproducible files)


@dataclass
class BagJob:
    """One bag to collect: road, direction ("ccw"/"cw"), carpet (surface name), seconds, seed."""

    name: str
    road: str
    direction: str
    carpet: str
    seconds: float
    seed: int


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def plan_jobs(cfg: CollectConfig) -> list[BagJob]:
    """The bags of a collection: (road, direction) x {own carpet, test carpet}."""
    from gvfrl.sim.worlds import list_roads, load_world

    roads = list(cfg.roads) or list_roads(cfg.world, "train")
    known = list_roads(cfg.world)
    for r in roads:
        if r not in known:
            raise ValueError(f"config field roads: unknown road {r!r} for world {cfg.world!r} (have {known})")
    test = list_roads(cfg.world, "test")
    test_carpet = load_world(cfg.world, test[0]).spec.surface if test else None
    jobs = []
    for i, road in enumerate(roads):
        own = load_world(cfg.world, road).spec.surface
        for j, d in enumerate(cfg.directions):
            seed = cfg.seed * 1000 + 10 * i + 2 * j
            jobs.append(BagJob(f"{road}_{d}_{own}", road, d, own, cfg.seconds_per_bag, seed))
            f = cfg.test_carpet_fraction
            if f > 0 and test_carpet and test_carpet != own:
                jobs.append(BagJob(f"{road}_{d}_{test_carpet}", road, d, test_carpet,
                                   cfg.seconds_per_bag * f / (1 - f), seed + 1))
    return jobs


class LocalizationError:
    """AMCL-like error: a smooth random field over the map (repeatable: the same at the same
    place in every bag and in the expert's recording) plus white jitter per message.

    Each of dx, dy (m) and dyaw (rad) is a sum of ``n_waves`` plane waves with random
    directions, wavelengths around ``bias_scale_m`` and phases, scaled to std ``bias_std`` /
    ``yaw_bias_std``. ``field_seed`` fixes the map; ``rng`` draws the jitter.
    """

    def __init__(self, cfg: LocalizationNoiseConfig, field_seed: int, rng: np.random.Generator | None = None,
                 n_waves: int = 6):
        g = np.random.default_rng(field_seed)
        self.cfg = cfg
        self.rng = rng or np.random.default_rng(field_seed + 1)
        ang = g.uniform(0, 2 * np.pi, (3, n_waves))
        lam = cfg.bias_scale_m * g.uniform(0.5, 1.5, (3, n_waves))
        self.kx, self.ky = 2 * np.pi * np.cos(ang) / lam, 2 * np.pi * np.sin(ang) / lam
        self.phase = g.uniform(0, 2 * np.pi, (3, n_waves))
        amp = g.normal(0, 1, (3, n_waves))
        amp /= np.sqrt(0.5 * (amp ** 2).sum(1, keepdims=True))
        self.amp = amp * np.array([[cfg.bias_std], [cfg.bias_std], [cfg.yaw_bias_std]])

    def bias(self, x, y) -> np.ndarray:
        """The field (..., 3) = (dx m, dy m, dyaw rad) at positions x, y (m)."""
        x, y = np.asarray(x, float)[..., None, None], np.asarray(y, float)[..., None, None]
        return (self.amp * np.sin(self.kx * x + self.ky * y + self.phase)).sum(-1)

    def localize_points(self, xy: np.ndarray) -> np.ndarray:
        """Positions (M, 2) as localization reports them (field only, no jitter)."""
        b = self.bias(xy[:, 0], xy[:, 1])
        return xy + b[:, :2]

    def sample(self, x: float, y: float) -> np.ndarray:
        """Error (dx, dy, dyaw) of one localization message at the true position (x, y)."""
        j = np.array([self.cfg.jitter_std, self.cfg.jitter_std, self.cfg.yaw_jitter_std])
        return self.bias(x, y) + j * self.rng.normal(0.0, 1.0, 3)


def _field_seed(cfg: CollectConfig) -> int:
    """The localization map's seed (one map per world and seed)."""
    return 4242 + 1000 * cfg.seed


def _interp_pose(p0, p1, w: float):
    return (p0[0] + w * (p1[0] - p0[0]), p0[1] + w * (p1[1] - p0[1]), _wrap(p0[2] + w * _wrap(p1[2] - p0[2])))


def collect_bag(job: BagJob, cfg: CollectConfig, waypoints: np.ndarray, out: Path, pbar=None,
                truth_images: bool = False) -> dict:
    """Drive one bag's worth and write it; returns its summary.

    ``waypoints`` are the expert's (counter-clockwise) centre waypoints of the road.
    """
    from gvfrl.envs.jackal import JackalLaneEnv
    from gvfrl.sim.controllers import RandomWalkController

    t_start = time.perf_counter()
    rng = np.random.default_rng(job.seed)
    from gvfrl.config import camera_model
    env = JackalLaneEnv(road=job.road, direction=job.direction, carpet=job.carpet, max_speed=cfg.max_speed,
                        time_limit=job.seconds + 10.0, random_start=cfg.random_start,
                        camera=camera_model(getattr(cfg, "camera", None)))
    env.reset(seed=job.seed)
    sim = env.sim
    wp = waypoints if job.direction == "ccw" else waypoints[::-1].copy()
    c = cfg.controller
    ctl = RandomWalkController.from_settings(wp, rng, c)
    # start the targets at the waypoint ahead on the branch being driven (a figure-8 may start
    # on its crossing, where the plain nearest waypoint can lie on the other branch)
    x0, y0, yaw0 = sim.pose
    ctl.start_index = initial_index(Road(ctl.wp, 0.38), (x0, y0), yaw0) + 1
    ctl.reset()
    amcl = LocalizationError(cfg.localization, _field_seed(cfg), rng)
    loc = cfg.localization
    dt = 0.1
    n_steps = int(round(job.seconds / dt))
    cam_every = int(round(10.0 / cfg.camera_rate_hz))
    imu_every = max(int(round(10.0 / cfg.imu_rate_hz)), 1) if cfg.imu_rate_hz > 0 else 0
    path = bag_path_for(out / job.name, cfg.format)
    jpeg = [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality)]
    truth = {k: [] for k in ("t", "x", "y", "yaw", "alpha", "beta", "speed", "steer", "target_speed")}
    images = []
    counts = dict(frames=0, dropped=0, poses=0, actions=0, imu=0, off_lane=0)
    bytes_jpeg = 0
    heap: list = []
    seq = 0

    def push(t_bag: float, kind: str, payload):
        nonlocal seq
        heapq.heappush(heap, (t_bag, seq, kind, payload))
        seq += 1

    def flush(w, upto: float):
        while heap and heap[0][0] <= upto:
            t_bag, _, kind, p = heapq.heappop(heap)
            tb = T0_NS + int(round(t_bag * NS))
            ts = T0_NS + int(round(p[0] * NS))
            if kind == "camera":
                w.write_jpeg(tb, ts, p[1])
            elif kind == "pose":
                w.write_pose(tb, ts, *p[1:])
            elif kind == "action":
                w.write_action(tb, ts, *p[1:])
            elif kind == "imu" and w.has("imu"):
                w.write_imu(tb, ts, yaw_rate=p[1], accel_x=p[2])

    next_pose_t = float(rng.uniform(0.0, 1.0 / loc.rate_hz))
    prev_v = sim.speed
    with BagWriter(path, cfg.format, cfg.bags) as w:
        for k in range(n_steps + 1):
            t = k * dt
            lab = sim.labels()
            x, y, yaw = sim.pose
            truth["t"].append(T0_NS + int(round(t * NS)))
            for key, v in (("x", x), ("y", y), ("yaw", yaw), ("alpha", lab.alpha), ("beta", lab.beta),
                           ("speed", sim.speed)):
                truth[key].append(v)
            counts["off_lane"] += int(abs(lab.track_pos) > 1.0)
            if truth_images:
                images.append(sim.render_policy())
            if k % cam_every == 0:
                if cfg.camera_drop_prob and rng.random() < cfg.camera_drop_prob:
                    counts["dropped"] += 1
                else:
                    ok, buf = cv2.imencode(".jpg", sim.render_sensor(), jpeg)
                    data = buf.tobytes()
                    bytes_jpeg += len(data)
                    push(t + 0.004 + 0.004 * rng.random(), "camera", (t, data))
                    counts["frames"] += 1
            if imu_every and k % imu_every == 0:
                push(t + 0.001, "imu", (t, float(sim.vehicle.omega), float((sim.speed - prev_v) / dt)))
                counts["imu"] += 1
            prev_v = sim.speed
            # the controller acts on the localized pose (true pose + the map's localization error)
            bx, by, byaw = amcl.bias(x, y)
            a = ctl.act(x + bx, y + by, yaw + byaw)
            truth["steer"].append(float(a[0]))
            truth["target_speed"].append(float(a[1]))
            if k == n_steps:
                break
            push(t + 0.002, "action", (t, float(a[0]), float(a[1])))
            counts["actions"] += 1
            p0 = (x, y, yaw)
            sim.step(a)
            p1 = sim.pose
            while next_pose_t < t + dt - 1e-12:
                px, py, pyaw = _interp_pose(p0, p1, (next_pose_t - t) / dt)
                e = amcl.sample(px, py)
                push(next_pose_t + loc.latency_s * (0.5 + rng.random()), "pose",
                     (next_pose_t, px + e[0], py + e[1], _wrap(pyaw + e[2])))
                counts["poses"] += 1
                next_pose_t += float(rng.uniform(1 - loc.rate_jitter, 1 + loc.rate_jitter)) / loc.rate_hz
            flush(w, t - 0.2)
            if pbar is not None:
                pbar.update(1)
        flush(w, float("inf"))
    if cfg.truth:
        arrays = {k: np.asarray(v) for k, v in truth.items()}
        if truth_images:
            arrays["policy_images"] = np.stack(images)
        np.savez_compressed(out / f"{job.name}.truth.npz", **arrays)
    secs = time.perf_counter() - t_start
    return {
        "bag": job.name, "road": job.road, "direction": job.direction, "carpet": job.carpet,
        "seconds": round(job.seconds, 2), "steps": n_steps, **counts,
        "pose_rate_hz": round(counts["poses"] / max(job.seconds, 1e-9), 2),
        "mean_speed": round(float(np.mean(truth["speed"])), 3),
        "mean_abs_alpha": round(float(np.mean(np.abs(truth["alpha"]))), 3),
        "jpeg_kb": round(bytes_jpeg / max(counts["frames"], 1) / 1024, 1),
        "wall_s": round(secs, 2), "path": str(path),
    }


def collect(cfg: CollectConfig, verbose: bool = True, truth_images: bool = False) -> list[dict]:
    """Collect every bag of :func:`plan_jobs` into ``cfg.out``; returns the per-bag summaries.

    Also writes ``waypoints/<road>.csv`` (expert centre waypoints), ``roads.yaml`` and
    ``collect_summary.json``. Refuses a non-empty ``out`` unless ``overwrite``.
    """
    from tqdm import tqdm

    from gvfrl.sim.worlds import load_world

    validate_collect(cfg)
    out = Path(cfg.out)
    if out.exists() and any(out.iterdir()):
        if not cfg.overwrite:
            raise FileExistsError(f"out={out} exists and is not empty; pass overwrite=true to replace it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = plan_jobs(cfg)
    specs, wps = [], {}
    for i, road in enumerate(dict.fromkeys(j.road for j in jobs)):
        world = load_world(cfg.world, road)
        field = LocalizationError(cfg.localization, _field_seed(cfg))
        wp = expert_waypoints(world.road, cfg.expert, np.random.default_rng(cfg.seed * 7919 + i),
                              localize=field.localize_points)
        wps[road] = wp
        save_waypoints(out / "waypoints" / f"{road}.csv", wp)
        for d in cfg.directions:
            specs.append(RoadSpec(pattern=f"{road}_{d}_*", waypoints=f"waypoints/{road}.csv", name=road,
                                  crossing=bool(world.spec.crossing), half_width=float(world.road.half_width)))
    save_roads_file(out / "roads.yaml", specs)
    summaries = []
    total = sum(int(round(j.seconds / 0.1)) for j in jobs)
    workers = max(1, min(cfg.workers or min(2, os.cpu_count() or 1), len(jobs)))
    with tqdm(total=total, unit="step", desc="collect", disable=not cfg.progress) as pbar:
        if workers == 1:
            for job in jobs:
                summaries.append(collect_bag(job, cfg, wps[job.road], out, pbar, truth_images))
        else:  # each bag depends only on its job's seed: the same files as one by one
            import concurrent.futures as cf
            import multiprocessing as mp

            from .pipeline import worker_env
            with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                        initializer=worker_env) as ex:
                futures = [ex.submit(collect_bag, job, cfg, wps[job.road], out, None, truth_images) for job in jobs]
                for job, fut in zip(jobs, futures):
                    summaries.append(fut.result())
                    pbar.update(int(round(job.seconds / 0.1)))
    (out / "collect_summary.json").write_text(json.dumps({"bags": summaries, "config": asdict(cfg)}, indent=1))
    if verbose:
        cols = ["bag", "seconds", "frames", "poses", "pose_rate_hz", "actions", "imu", "mean_speed",
                "mean_abs_alpha", "off_lane", "jpeg_kb", "wall_s"]
        rows = [cols] + [[str(s[c]) for c in cols] for s in summaries]
        wd = [max(len(r[i]) for r in rows) for i in range(len(cols))]
        for r in rows:
            print("  ".join(v.ljust(wd[i]) for i, v in enumerate(r)))
        print(f"wrote {len(summaries)} bags to {out}")
    return summaries
