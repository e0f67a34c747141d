"""Closed-loop evaluation runs in the Jackal simulator (appendix, "Test Results").

Each run drives one policy on one road, direction and maximum speed for ``duration_s`` seconds
from the same start pose. The policy's command is clipped to the action box: steering to
[-pi/2, pi/2] rad and the target speed to [0, max speed] m/s ("the speed command was clipped
at the maximum target speed"). Leaving the lane (unclipped |alpha| > 1, the environment's
termination) is an emergency stop: the run ends there and is reported (``left_lane`` and the
stop time). A grid of runs executes in spawned worker processes.

Seeds: a run's seed derives from the base seed and the run's name only
(:func:`run_seed`), so any run is reproduced exactly alone, in a grid, serially or in parallel.
"""

from __future__ import annotations

import contextlib
import math
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np

from .metrics import RunMetrics, run_metrics

__all__ = ["RunSpec", "RunResult", "TRACE_COLUMNS", "run_seed", "make_grid", "run_one",
           "run_grid", "base_road", "is_damaged"]

#: Columns of a run's per-step trace (one row per 10 Hz control step, after the step).
TRACE_COLUMNS = ("t", "x", "y", "yaw", "alpha", "beta", "speed", "steer", "target_speed",
                 "reward", "s", "track_pos", "cmd_steer", "cmd_speed")

HALF_PI = math.pi / 2


def base_road(road: str) -> str:
    """The road without its damaged-marking suffix ("oval-D" -> "oval")."""
    return road[:-2] if road.endswith("-D") else road


def is_damaged(road: str) -> bool:
    """True for the damaged-marking variants (suffix "-D")."""
    return road.endswith("-D")


@dataclass(frozen=True)
class RunSpec:
    """One evaluation run. ``max_speed`` m/s, ``duration_s`` s, direction "ccw" / "cw"."""

    method: str
    road: str
    direction: str
    max_speed: float
    duration_s: float

    @property
    def experiment(self) -> str:
        """The paper's experiment name, e.g. "GVF-BCQ-0.4-CCW-D"."""
        suffix = "-D" if is_damaged(self.road) else ""
        return f"{self.method}-{self.max_speed:g}-{self.direction.upper()}{suffix}"

    @property
    def name(self) -> str:
        """Unique run name (file stem), e.g. "GVF-BCQ-0.4-CCW__oval-D"."""
        return f"{self.method}-{self.max_speed:g}-{self.direction.upper()}__{self.road}"


@dataclass
class RunResult:
    """A finished run: its per-step trace (arrays keyed by :data:`TRACE_COLUMNS`), metrics,
    the emergency-stop time (s, None when the run lasted its full duration), the distance
    driven along the road (m, signed, + in the driving direction) and laps completed."""

    spec: RunSpec
    seed: int
    trace: dict
    metrics: RunMetrics
    stop_time_s: float | None
    distance_m: float
    laps: float
    road_length_m: float = field(default=0.0)


def run_seed(base_seed: int, name: str) -> int:
    """Seed of the run ``name`` (depends on nothing else)."""
    ss = np.random.SeedSequence([int(base_seed) & 0xFFFFFFFF, zlib.crc32(name.encode())])
    return int(ss.generate_state(1, np.uint32)[0])


def _get(cfg, key, default=None):
    return cfg.get(key, default) if hasattr(cfg, "get") else getattr(cfg, key, default)


def method_name(cfg) -> str:
    """``cfg.method`` or the policy's label."""
    return _get(cfg, "method") or _get(cfg.policy, "label") or _get(cfg.policy, "name")


def make_grid(cfg) -> list[RunSpec]:
    """The runs of ``cfg.grid`` (roads x max speeds x directions), validated."""
    from gvfrl.sim.worlds import list_roads
    grid = cfg.grid
    known = set(list_roads("jackal"))
    for road in grid.roads:
        if road not in known:
            raise ValueError(f"grid.roads: unknown Jackal road {road!r}; known: {sorted(known)}")
    for d in grid.directions:
        if d not in ("ccw", "cw"):
            raise ValueError(f"grid.directions: must be 'ccw' or 'cw', got {d!r}")
    for v in grid.max_speeds:
        if not float(v) > 0:
            raise ValueError(f"grid.max_speeds: must be > 0 m/s, got {v!r}")
    if not float(cfg.duration_s) > 0:
        raise ValueError(f"duration_s: must be > 0 s, got {cfg.duration_s!r}")
    method = method_name(cfg)
    return [RunSpec(method, road, d, float(v), float(cfg.duration_s))
            for road in grid.roads for v in grid.max_speeds for d in grid.directions]


def _clip_action(raw, max_speed: float, name: str) -> np.ndarray:
    a = np.asarray(raw, np.float64).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"run {name}: the policy returned an invalid action {raw!r} "
                         f"(need 2 finite values [steer rad, target speed m/s])")
    return np.array([min(max(a[0], -HALF_PI), HALF_PI), min(max(a[1], 0.0), max_speed)],
                    np.float32)


def run_one(cfg, spec: RunSpec, policy=None) -> RunResult:
    """Drive one run and return its trace and metrics.

    Args:
        cfg: the evaluation config (``env``, ``policy``, ``seed``).
        spec: the run.
        policy: a ready :class:`~gvfrl.evaluation.policies.DrivingPolicy`; None builds
            ``cfg.policy`` with :func:`~gvfrl.evaluation.policies.make_policy`.
    """
    from gvfrl.config import make_env_from_config

    from .policies import make_policy

    seed = run_seed(_get(cfg, "seed", 0), spec.name)
    env = make_env_from_config(cfg.env, road=spec.road, direction=spec.direction,
                               max_speed=spec.max_speed, time_limit=spec.duration_s)
    if policy is None:
        policy = make_policy(cfg, env, seed=seed + 1)
    obs, info = env.reset(seed=seed)
    policy.reset(env)
    n_steps = int(round(spec.duration_s / env.dt))
    length = float(env.road.length)
    rows = np.zeros((n_steps, len(TRACE_COLUMNS)), np.float64)
    s_prev, dist, left = float(info["s"]), 0.0, False
    k = 0
    for k in range(n_steps):
        cmd = np.asarray(policy.act(obs, info), np.float64).reshape(-1)
        a = _clip_action(cmd, spec.max_speed, spec.name)
        obs, reward, terminated, _, info = env.step(a)
        x, y, yaw = (float(v) for v in info["pose"])
        ds = (float(info["s"]) - s_prev + 0.5 * length) % length - 0.5 * length
        dist += ds
        s_prev = float(info["s"])
        rows[k] = ((k + 1) * env.dt, x, y, yaw, info["alpha"], info["beta"], info["speed"],
                   a[0], a[1], reward, info["s"], info["track_pos"], cmd[0], cmd[1])
        if terminated:
            left = True
            break
    rows = rows[:k + 1]
    env.close()
    trace = {c: rows[:, i].copy() for i, c in enumerate(TRACE_COLUMNS)}
    metrics = run_metrics(trace["reward"], trace["speed"], trace["alpha"], trace["beta"],
                          np.stack([trace["steer"], trace["target_speed"]], 1),
                          hz=1.0 / env.dt, left_lane=left)
    return RunResult(spec, seed, trace, metrics, float(trace["t"][-1]) if left else None,
                     dist, dist / length, length)


@contextlib.contextmanager
def _torch_threads(threads):
    """torch intra-op threads set to ``threads`` (``policy.torch_threads``) inside, restored
    after; None or 0 leaves them alone."""
    if not threads:
        yield
        return
    import torch
    before = torch.get_num_threads()
    torch.set_num_threads(max(int(threads), 1))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _worker(cfg_container: dict, spec: RunSpec) -> RunResult:
    """One run in a worker process (torch intra-op threads capped for learned actors)."""
    from omegaconf import OmegaConf
    with _torch_threads(cfg_container.get("policy", {}).get("torch_threads")):
        return run_one(OmegaConf.create(cfg_container), spec)


def run_grid(cfg, specs: list[RunSpec] | None = None, workers: int | None = None,
             progress: bool | None = None) -> list[RunResult]:
    """Run ``specs`` (default: :func:`make_grid`) in ``workers`` spawned processes.

    Results come back in the order of ``specs``. ``workers`` <= 1 runs serially here.
    """
    from omegaconf import OmegaConf
    from tqdm import tqdm

    specs = make_grid(cfg) if specs is None else list(specs)
    workers = int(_get(cfg, "workers", 2) if workers is None else workers)
    progress = bool(_get(cfg, "progress", True) if progress is None else progress)
    bar = tqdm(total=len(specs), desc="evaluate", unit="run", disable=not progress)
    results: list[RunResult | None] = [None] * len(specs)
    try:
        if workers <= 1 or len(specs) <= 1:
            with _torch_threads(_get(_get(cfg, "policy", {}), "torch_threads", None)):
                for i, spec in enumerate(specs):
                    results[i] = run_one(cfg, spec)
                    bar.update(1)
        else:
            container = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True) \
                if not isinstance(cfg, dict) else cfg
            with ProcessPoolExecutor(max_workers=min(workers, len(specs)),
                                     mp_context=get_context("spawn")) as pool:
                futures = {pool.submit(_worker, container, spec): i
                           for i, spec in enumerate(specs)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update(1)
    finally:
        bar.close()
    return results  # type: ignore[return-value]
