"""A pure-pursuit lap of a road, drawn: camera-frame strip, top-down trajectory, lap metrics.

Used by ``python -m gvfrl.pipeline`` as its first stage (a look at both simulated worlds)
and callable on its own: ``python -m gvfrl.preview`` writes into ``outputs/preview``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

__all__ = ["preview_lap"]


def _lap(env, ctrl, max_steps: int, n_frames: int):
    obs, info = env.reset(seed=0)
    road_len = env.sim.road.length
    rec = {k: [] for k in ("reward", "speed", "alpha", "beta", "action", "xy")}
    frames, travelled, prev_s = [], 0.0, info["s"]
    term = False
    for t in range(max_steps):
        a = ctrl.act(*info["pose"])
        obs, r, term, trunc, info = env.step(a)
        ds = (info["s"] - prev_s + road_len / 2) % road_len - road_len / 2
        travelled += ds
        prev_s = info["s"]
        for k, v in (("reward", r), ("speed", info["speed"]), ("alpha", info["alpha"]),
                     ("beta", info["beta"]), ("action", a), ("xy", info["pose"][:2])):
            rec[k].append(v)
        frames.append(obs["pixels"][0])
        if term or trunc or travelled >= road_len:
            break
    pick = np.linspace(0, len(frames) - 1, n_frames).round().astype(int)
    return rec, [frames[i] for i in pick], term


def _plot(road, xy, alphas, title, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 5))
    for off in (road.half_width, -road.half_width):
        e = road.offset_curve(off)
        ax.plot(*np.vstack([e, e[:1]]).T, color="0.3", lw=1)
    ax.plot(*np.vstack([road.points, road.points[:1]]).T, "--", color="0.7", lw=0.8)
    sc = ax.scatter(*np.asarray(xy).T, c=np.abs(alphas), s=3, cmap="viridis", vmin=0, vmax=1)
    fig.colorbar(sc, ax=ax, label="|alpha|")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def preview_lap(world: str, road: str, out_dir, speed: float | None = None,
                n_frames: int = 8) -> dict:
    """Drive one lap of ``road`` with pure pursuit and write ``<world>_<road>_frames.png``,
    ``<world>_<road>_trajectory.png`` and ``<world>_<road>_metrics.json`` into ``out_dir``.
    Returns the lap's metrics (see :func:`gvfrl.evaluation.metrics.run_metrics`)."""
    from .envs import JackalLaneEnv, TorcsLikeEnv
    from .evaluation.metrics import run_metrics
    from .controllers import CarPurePursuit, PurePursuit
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if world == "jackal":
        env = JackalLaneEnv(road=road, max_speed=speed or 0.4)
        ctrl = PurePursuit(env.road.points, speed=speed or 0.4)
        max_steps = 6000
    else:
        env = TorcsLikeEnv(roads=[road], max_steps=100000)
        ctrl = CarPurePursuit(env.sim.road.points, speed_cmd=0.0)
        max_steps = 20000
    rec, frames, left = _lap(env, ctrl, max_steps, n_frames)
    m = run_metrics(rec["reward"], rec["speed"], rec["alpha"], rec["beta"],
                    np.asarray(rec["action"]), left_lane=left).as_dict()
    m.update(world=world, road=road, controller=type(ctrl).__name__)
    stem = f"{world}_{road}"
    strip = np.concatenate([np.pad(f, ((2, 2), (2, 2)), constant_values=255) for f in frames], 1)
    cv2.imwrite(str(out / f"{stem}_frames.png"),
                cv2.resize(strip, None, fx=3, fy=3, interpolation=cv2.INTER_NEAREST))
    _plot(env.sim.road, rec["xy"], rec["alpha"], f"{world}/{road}: pure-pursuit lap",
          out / f"{stem}_trajectory.png")
    (out / f"{stem}_metrics.json").write_text(json.dumps(m, indent=2))
    return m


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "outputs/preview")
    for w, r in (("jackal", "rectangle_round"), ("torcs", "dirt-4")):
        print(json.dumps(preview_lap(w, r, out)))
