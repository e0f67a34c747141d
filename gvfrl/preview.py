"""A pure-pursuit lap of a road, drawn: camera-frame strip, top-down trajectory, lap metrics;
and the simulator's conditions (issue 13), each shown off and on in the policy image.

Used by ``python -m gvfrl.pipeline`` as its first stage (a look at both simulated worlds)
and callable on its own: ``python -m gvfrl.preview`` writes into ``outputs/preview``;
``python -m gvfrl.preview --conditions docs/images`` draws the conditions' figures of
docs/simulator.md.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

__all__ = ["preview_lap", "preview_conditions", "glare_pose"]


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
    from .sim.controllers import CarPurePursuit, PurePursuit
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


def glare_pose(sim, lamp_index: int = 0, along: float = 0.0) -> tuple[float, float, float]:
    """A vehicle pose (x, y, yaw) whose camera sees lamp ``lamp_index``'s mirror image on the
    centre of the left tape ``along`` m down the road, facing the lamp."""
    scene, road, cam = sim.world.scene, sim.road, sim.camera
    lamp = np.array(scene.lamps[lamp_index])
    p, hd = road.point_at(along)
    target = p + (road.half_width + 0.025) * np.array([-np.sin(hd), np.cos(hd)])
    q = cam.mount_height / (cam.mount_height + scene.lamp_height)
    camera = (target - q * lamp) / (1 - q)
    yaw = float(np.arctan2(*(lamp - camera)[::-1]))
    xy = camera - cam.mount_x * np.array([np.cos(yaw), np.sin(yaw)])
    return float(xy[0]), float(xy[1]), yaw


def _condition_rows(road: str):
    """(label, env off, env on, poses) for each condition; a pose is (x, y, yaw, omega, v)
    or a road position s (m) to sit on the centre line."""
    import dataclasses

    from .envs import ImageEffects, JackalLaneEnv
    from .sim.scene import SceneConfig
    none, plain = ImageEffects.none(), SceneConfig.none()

    def env(scene=plain, fx=none, **kw):
        e = JackalLaneEnv(road=road, scene=scene, effects=fx, actuation_noise=False, **kw)
        e.reset(seed=0)
        return e

    def only(**kw):
        return dataclasses.replace(plain, **kw)

    full = SceneConfig()
    lit = only(ambient=full.ambient, window=full.window, lamps=full.lamps,
               furniture=full.furniture)
    carpet = only(strip_contrast=full.strip_contrast, strip_tint=full.strip_tint,
                  pile_shading=full.pile_shading, seam_depth=full.seam_depth)
    along = [1.0, 4.0, 8.0, 12.0]  # m down the road
    rows = [
        ("lighting", env(), env(lit), along),
        ("carpet strips, seams", env(), env(carpet), along),
        ("clutter", env(), env(only(furniture=full.furniture, boxes=full.boxes,
                                    cables=full.cables)), None),
    ]
    room_on = env(full, dataclasses.replace(none, glare=0.9))
    rows.append(("glare", env(full), room_on, "glare"))
    shadow_on = env(full, dataclasses.replace(none, robot_shadow=0.8))
    rows.append(("robot shadow", env(full), shadow_on, "shadow"))
    rows.append(("motion blur", env(full), env(full, dataclasses.replace(none, motion_blur_s=0.03)),
                 "turn"))
    shake = dataclasses.replace(none, shake=1.0)
    rows.append(("camera shake", env(full), env(full, shake), "shake"))
    return rows


def _poses(kind, sim_on, n: int = 4):
    import math
    road = sim_on.road
    if kind is None:  # the clutter: look off the road, across the lane
        out = []
        for s in np.linspace(0.5, road.length * 0.8, n):
            p, hd = road.point_at(float(s))
            out.append((p[0], p[1], hd + 0.9 * (1 if len(out) % 2 else -1), 0.0, 0.0))
        return out
    if isinstance(kind, list):
        out = []
        for s in kind:
            p, hd = road.point_at(s % road.length)
            out.append((p[0], p[1], hd, 0.0, 0.0))
        return out
    if kind == "glare":
        return [glare_pose(sim_on, i % len(sim_on.world.scene.lamps), 1.0 + 2.0 * i) + (0.0, 0.0)
                for i in range(n)]
    if kind == "shadow":
        out = []
        for s in np.linspace(0.5, road.length * 0.7, n):
            p, _ = road.point_at(float(s))
            behind = sim_on.world.scene.window_azimuth + math.pi  # the window behind the robot
            out.append((p[0], p[1], behind + 0.3 * (len(out) - 1.5), 0.0, 0.0))
        return out
    out = []
    for i, s in enumerate(np.linspace(0.5, road.length * 0.7, n)):
        p, hd = road.point_at(float(s))
        out.append((p[0], p[1], hd, 1.2 + 0.3 * i, 0.4))  # a fast turn
    return out


def _render(env, pose, shake_seed=None) -> np.ndarray:
    sim = env.sim
    v = sim.vehicle
    v.x, v.y, v.yaw, v.omega, v.v = pose
    if shake_seed is not None:  # the shake the step would draw at this yaw rate
        rng = np.random.default_rng(shake_seed)
        amp = sim.effects.shake * sim.world.surface.shake * abs(v.omega)
        c = 0.03
        sim.shake = tuple(float(np.clip(rng.normal(0, amp), -c, c)) for _ in range(2))
    return sim.render_policy()


def preview_conditions(out_dir, road: str = "rectangle_round", scale: int = 2) -> list[Path]:
    """Draw each condition off (top row) and on (bottom row) at four poses of ``road`` into
    ``out_dir/conditions_<k>.png`` (a few conditions per file), plus the dressed room seen
    from above (``room_<road>.png``). Returns the paths written."""
    from .sim.scene import dress_world
    from .sim.worlds import load_world
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = _condition_rows(road)
    blocks = []
    for label, off, on, kind in rows:
        poses = _poses(kind, on.sim)
        seed = 7 if label == "camera shake" else None
        top = np.concatenate([_render(off, p) for p in poses], 1)
        bottom = np.concatenate([_render(on, p, seed) for p in poses], 1)
        parts = [top, np.full((2, top.shape[1]), 255, np.uint8), bottom]
        if label == "glare":  # white tape turning whiter is hard to see: add 3 x |on - off|
            diff = np.clip(3 * np.abs(bottom.astype(int) - top), 0, 255).astype(np.uint8)
            parts += [np.full((2, top.shape[1]), 255, np.uint8), diff]
            label = "glare (third row: 3 x difference)"
        block = np.concatenate(parts, 0)
        block = cv2.resize(block, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        head = np.full((22, block.shape[1]), 255, np.uint8)
        cv2.putText(head, f"{label}: off (top) / on (bottom)", (4, 16), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5, 0, 1, cv2.LINE_AA)
        blocks.append(np.concatenate([head, block, np.full((6, block.shape[1]), 255, np.uint8)], 0))
    paths = []
    per_file = 4
    for k in range(0, len(blocks), per_file):
        p = out / f"conditions_{k // per_file + 1}.png"
        cv2.imwrite(str(p), np.concatenate(blocks[k:k + per_file], 0),
                    [cv2.IMWRITE_PNG_COMPRESSION, 9])
        paths.append(p)
    room = dress_world(load_world("jackal", road)).texture
    small = cv2.resize(room, (480, int(480 * room.shape[0] / room.shape[1])),
                       interpolation=cv2.INTER_AREA)
    p = out / f"room_{road}.png"
    cv2.imwrite(str(p), small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    paths.append(p)
    return paths


def main(argv: list[str] | None = None) -> None:
    """``python -m gvfrl.preview [OUT]`` or ``python -m gvfrl.preview --conditions [OUT]``."""
    import argparse
    ap = argparse.ArgumentParser(prog="python -m gvfrl.preview", description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="?", default="outputs/preview", help="output folder (default: %(default)s)")
    ap.add_argument("--conditions", action="store_true",
                    help="draw the simulator's conditions (docs/simulator.md) instead of the laps")
    args = ap.parse_args(argv)
    if args.conditions:
        for p in preview_conditions(args.out):
            print(p)
        return
    for w, r in (("jackal", "rectangle_round"), ("torcs", "dirt-4")):
        print(json.dumps(preview_lap(w, r, Path(args.out))))


if __name__ == "__main__":
    main()
