"""Where on the road the evaluation runs leave the lane, and what the camera saw there.

Reads the ``summary.csv`` and ``runs/*.csv`` traces of any number of evaluation folders
(``outputs/<run>/eval/<method>/seed<k>``), takes every run that left the lane, and places its
*departure* on the road: the last step before the stop at which |alpha| was below 0.25 (from
there the run leaves the centre and does not come back), as an arc length in the file's order
(a clockwise run's is mirrored), so that the stops of both directions, of every policy and of a
damaged road and its intact base share one axis. Departures less than ``--radius`` m apart
along the road form a *spot*. For each spot, on the ``--window`` m of road the stopped runs
drove just before it: the sharpest bend (radius, and its turn in the driving direction), and
the damage of the markings measured on the textures, the road file's damaged texture against
its base's texel for texel (the floors are identical, tests/test_sim_worlds.py): tape lost
(missing or faded) and stray tape added (cm^2), each with its rank among every position of the
road (the fraction of the road's positions with less of it).

One JSON line per road (its spots, with counts, directions, speeds, the folders' labels and
the damage before each) and, with ``--png DIR``, one figure per road: the top-down map with
every stop, and for its ``--show`` largest spots the policy image at one of their departures
and 0.5 m of travel before it, rendered on the damaged road and on its intact base at the same pose (image
effects off, so only the markings differ).

    python bench/stop_spots.py outputs/*/eval/gvf_bcq/seed* --roads stairs-D,stairs \
        --experiment results_skyline --png docs/results/readable/stop_spots
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import os
from collections import defaultdict
from pathlib import Path

import numpy as np

CONF = Path(__file__).resolve().parents[1] / "conf"


def read_stops(folders: list[str]) -> list[dict]:
    """Every run of the folders that left the lane: its summary row, trace and folder label."""
    stops = []
    for folder in folders:
        summary = Path(folder) / "summary.csv"
        if not summary.exists():
            raise FileNotFoundError(f"{summary}: no summary.csv (pass evaluation folders "
                                    f"outputs/<run>/eval/<method>/seed<k>)")
        label = os.path.normpath(folder)
        for row in csv.DictReader(open(summary)):
            if row["left_lane"] != "True":
                continue
            trace = Path(folder) / "runs" / f"{row['run']}.csv"
            if not trace.exists():
                raise FileNotFoundError(f"{trace}: the trace of a stopped run is missing")
            with open(trace) as f:
                steps = list(csv.DictReader(f))
            stops.append({"folder": label, "run": row["run"], "road": row["road"],
                          "base_road": row["base_road"], "direction": row["direction"],
                          "max_speed": float(row["max_speed"]), "stop_time_s": float(row["stop_time_s"]),
                          "trace": {k: np.array([float(s[k]) for s in steps]) for k in ("t", "x", "y", "yaw", "alpha")}})
    return stops


def file_arc(road, x: float, y: float) -> float:
    """Arc length (m) of the point's projection on the road in the file's order."""
    i = int(road.nearest_index(np.array([[x, y]]))[0])
    return float(i * road.spacing)


def place(stop: dict, road) -> float:
    """Where a stopped run left the lane: its departure's arc length (m, file order)."""
    tr = stop["trace"]
    j = departure(tr)
    return file_arc(road, tr["x"][j], tr["y"][j])


def cluster(values: list[float], length: float, radius: float) -> list[list[int]]:
    """Indices of ``values`` (arc lengths on a loop of ``length`` m) grouped into runs whose
    neighbours lie less than ``radius`` m apart."""
    if not values:
        return []
    order = sorted(range(len(values)), key=lambda i: values[i])
    groups = [[order[0]]]
    for a, b in zip(order, order[1:]):
        if values[b] - values[a] < radius:
            groups[-1].append(b)
        else:
            groups.append([b])
    if len(groups) > 1 and values[order[0]] + length - values[order[-1]] < radius:
        groups[0] = groups.pop() + groups[0]  # the loop closes
    return groups


def loop_gap(a, b, length: float):
    """Distance (m) between arc lengths ``a`` and ``b`` on a loop of ``length`` m, either way round."""
    return np.abs((np.asarray(a) - b + length / 2) % length - length / 2)


def window_before(road, s_file: float, direction: str, window: float) -> np.ndarray:
    """Waypoint indices of the ``window`` m of road that a run in ``direction`` drives just
    before the arc length ``s_file`` (m, file order), in driving order."""
    n = len(road.points)
    k = int(round(s_file / road.spacing))
    span = int(math.ceil(window / road.spacing))
    idx = np.arange(k - span, k + 1) if direction == "ccw" else np.arange(k + span, k - 1, -1)
    return idx % n


class Damage:
    """The damage of a road's markings against its intact base, texel for texel (the floors
    are identical, tests/test_sim_worlds.py): tape lost (missing or faded: darker by more than
    ``threshold`` gray levels) and stray tape added (brighter), on the texels whose nearest
    centreline waypoint lies in the ``window`` m of road and which lie within the lane's half
    width + ``reach`` m of it (a texel nearer another stretch of the road counts there)."""

    def __init__(self, damaged, intact, window: float, threshold: int = 25, reach: float = 0.5):
        from scipy.spatial import cKDTree
        self.road, self.window = damaged.road, window
        diff = damaged.gray.astype(np.int16) - intact.gray.astype(np.int16)
        rows, cols = np.nonzero(np.abs(diff) > threshold)  # the changed texels only
        xy = np.stack([damaged.x0 + (cols + 0.5) * damaged.res, damaged.y1 - (rows + 0.5) * damaged.res], 1)
        dist, nearest = cKDTree(self.road.points).query(xy)
        keep = dist < self.road.half_width + reach
        self.nearest, self.lost = nearest[keep], diff[rows, cols][keep] < 0
        self.area = damaged.res ** 2 * 1e4  # cm^2 a texel

    def before(self, s_file: float, direction: str) -> dict:
        """Tape lost and stray tape (cm^2) on the ``window`` m of road a run in ``direction``
        drives before the arc length ``s_file`` (m, file order)."""
        inside = np.isin(self.nearest, window_before(self.road, s_file, direction, self.window))
        return {"tape_lost_cm2": round(float((inside & self.lost).sum() * self.area), 1),
                "stray_cm2": round(float((inside & ~self.lost).sum() * self.area), 1)}

    def rank(self, s_file: float, direction: str, step: float = 0.25) -> dict:
        """The damage before ``s_file`` with, for each measure, the fraction of the road's
        positions (every ``step`` m, same direction) that have less of it."""
        here = self.before(s_file, direction)
        every = [self.before(s, direction) for s in np.arange(0.0, self.road.length, step)]
        out = dict(here)
        for key, v in here.items():
            out[key.replace("_cm2", "_rank")] = round(float(np.mean([e[key] < v for e in every])), 2)
        return out


def corner_before(road, s_file: float, direction: str, window: float) -> dict:
    """The sharpest bend on the ``window`` m of road a run in ``direction`` drives before
    ``s_file`` (m, file order): its radius (m) and its turn in the driving direction."""
    kappa = road.curvature()[window_before(road, s_file, direction, window)]
    j = int(np.argmax(np.abs(kappa)))
    left = (kappa[j] > 0) == (direction == "ccw")  # reversing the road mirrors the turn
    if abs(kappa[j]) < 0.1:
        return {"radius_m": None, "turn": "straight"}
    return {"radius_m": round(float(1.0 / abs(kappa[j])), 2), "turn": "left" if left else "right"}


def corners(road, sharp: float = 0.6, merge: float = 0.4) -> list[dict]:
    """The road's corners: runs of waypoints whose bend radius is below ``sharp`` m (runs
    less than ``merge`` m apart are one corner), each as its centre's arc length (m, file
    order) and its smallest radius (m)."""
    kappa = np.abs(road.curvature())
    tight = kappa > 1.0 / sharp
    if tight.all() or not tight.any():
        return []
    start = int(np.flatnonzero(~tight)[0])  # walk the loop from a waypoint outside any corner
    out, run = [], []

    def close(run):
        out.append({"s_m": round(float(run[len(run) // 2] * road.spacing), 2),
                    "radius_m": round(float(1.0 / kappa[run].max()), 2)})
    for i in list(range(start, len(kappa))) + list(range(start)):
        if tight[i]:
            run.append(i)
        elif run:
            close(run)
            run = []
    if run:
        close(run)
    out.sort(key=lambda c: c["s_m"])
    merged = []
    for c in out:  # a bend whose radius wobbles across the threshold is one corner
        if merged and c["s_m"] - merged[-1]["s_m"] < merge:
            merged[-1]["radius_m"] = min(merged[-1]["radius_m"], c["radius_m"])
        else:
            merged.append(c)
    if len(merged) > 1 and merged[0]["s_m"] + road.length - merged[-1]["s_m"] < merge:
        merged[0]["radius_m"] = min(merged[0]["radius_m"], merged.pop()["radius_m"])
    return merged


def corner_table(road, group: list[dict], base: str, damages: dict, reach: float = 1.0) -> list[dict]:
    """Per corner and direction: the stopped runs whose departure lies within ``reach`` m of
    the corner's centre and nearer to it than to any other corner (on the damaged roads, and on
    the intact base), the corner's turn, and the damage on the metre of road before its centre."""
    cs = corners(road)
    def gap(a, b):
        return float(loop_gap(a, b, road.length))
    nearest = {}
    for i, st in enumerate(group):
        if cs:
            j = min(range(len(cs)), key=lambda j: gap(st["s_file"], cs[j]["s_m"]))
            if gap(st["s_file"], cs[j]["s_m"]) < reach:
                nearest[i] = j
    rows = []
    for j, c in enumerate(cs):
        row = dict(c)
        for d in ("ccw", "cw"):
            near = [group[i] for i, k in nearest.items() if k == j and group[i]["direction"] == d]
            cell = {"turn": corner_before(road, c["s_m"], d, 0.05)["turn"],
                    "damaged_stops": sum(st["road"] != base for st in near),
                    "intact_stops": sum(st["road"] == base for st in near)}
            for n, dmg in damages.items():
                cell[f"damage:{n}"] = dmg.before(c["s_m"], d)
            row[d] = cell
        rows.append(row)
    return rows


def spearman(x, y) -> float | None:
    """Spearman's rank correlation (average ranks for ties); None when either is constant."""
    from scipy.stats import spearmanr
    if len(set(x)) < 2 or len(set(y)) < 2:
        return None
    return round(float(spearmanr(x, y).statistic), 3)


EARLY_M = 0.5  # m of travel before the departure: the second frame of a spot's figure


def departure(trace: dict, centre: float = 0.25) -> int:
    """Index of the last step before the stop at which |alpha| was below ``centre`` (the run
    leaves the centre there and does not come back); 0 if it never was."""
    inside = np.flatnonzero(np.abs(trace["alpha"]) < centre)
    return int(inside[-1]) if len(inside) else 0


TAPE = 170  # gray level above which a clean render's pixel is tape (floor <= 160, tape 235)


def tape_in_view(env_damaged, env_intact, pose, env_bare=None) -> dict:
    """Pixels of the policy image at ``pose`` (m, m, rad) that are lane tape on the intact road
    without its room (``lane_px``; on the intact road itself without ``env_bare``), the share
    of them still tape on the damaged one (``visible``: a gap, a fade or a dim light removes
    it), the damaged image's bright pixels that are neither lane tape nor the room's
    (``stray_px``), and with ``env_bare`` the pixels the room makes as bright as tape
    (``room_bright_px``: the carpet under a lamp's pool of light, lit boxes and furniture)."""
    lane = _render(env_bare if env_bare is not None else env_intact, pose) > TAPE
    room = (_render(env_intact, pose) > TAPE) & ~lane if env_bare is not None else np.zeros_like(lane)
    seen = _render(env_damaged, pose) > TAPE
    n = int(lane.sum())
    return {"lane_px": n, "visible": float((lane & seen).sum() / n) if n else None,
            "stray_px": int((seen & ~lane & ~room).sum()), "room_bright_px": int(room.sum())}


def visibility(stops: list[dict], road, env_damaged, env_intact, env_bare, near: float = 0.1,
               gap_s: float = 5.0) -> dict:
    """What the camera shows at each departure (:func:`tape_in_view`: the share of the lane
    tape still visible, the pixels the room makes as bright as tape), against the same run's earlier
    passes of the same place (the step of each earlier pass nearest to it, within ``near`` m,
    at least ``gap_s`` s before) and the runs as a whole (every 10th step): medians, and the
    share of departures that see less of the lane than the median of their own earlier passes."""
    keys = ("visible", "room_bright_px")
    dep, earlier, every = ({k: [] for k in keys} for _ in range(3))
    lower = []
    for st in stops:
        tr = st["trace"]
        at = lambda k: tape_in_view(env_damaged, env_intact, (tr["x"][k], tr["y"][k], tr["yaw"][k]),  # noqa: E731
                                    env_bare)
        j = departure(tr)
        for k in range(0, j, 10):
            _push(every, at(k))
        here = at(j)
        _push(dep, here)
        s_all = road.nearest_index(np.stack([tr["x"], tr["y"]], 1)) * road.spacing
        d = loop_gap(s_all, s_all[j], road.length)
        cand = np.flatnonzero((d < near) & (tr["t"] < tr["t"][j] - gap_s))
        passes = []
        for group in (np.split(cand, np.flatnonzero(np.diff(cand) > 1) + 1) if len(cand) else []):
            v = at(int(group[np.argmin(d[group])]))
            _push(earlier, v)
            if v["visible"] is not None:
                passes.append(v["visible"])
        if passes and here["visible"] is not None:
            lower.append(here["visible"] < float(np.median(passes)))
    out = {"departures": len(stops), "earlier_passes": len(earlier["room_bright_px"])}
    for k in keys:
        out[f"{k}_at_departure_median"] = _median(dep[k])
        out[f"{k}_earlier_median"] = _median(earlier[k])
        out[f"{k}_over_the_runs_median"] = _median(every[k])
    out["departures_seeing_less_lane_than_their_earlier_passes"] = f"{sum(lower)}/{len(lower)}" if lower else None
    return out


def _push(acc: dict, values: dict) -> None:
    for k in acc:
        if values[k] is not None:
            acc[k].append(values[k])


def example(members: list[dict]) -> dict:
    """The stop a figure shows for a spot: of the spot's most common direction, the longest run."""
    counts = _count(m["direction"] for m in members)
    common = max(sorted(counts), key=lambda d: counts[d])
    return max((m for m in members if m["direction"] == common), key=lambda m: m["stop_time_s"])


def _median(v) -> float | None:
    return round(float(np.median(v)), 3) if len(v) else None


def _render(env, pose) -> np.ndarray:
    sim = env.unwrapped.sim
    sim.vehicle.reset(float(pose[0]), float(pose[1]), float(pose[2]), 0.0)
    return sim.render_policy()


@functools.lru_cache(maxsize=None)
def _clean_env(road: str, experiment: str | None, room: bool = True):
    """The evaluation's env of ``road`` with the ``experiment``'s camera, image effects off
    (``room=False``: without the room, floor and tape only); built once per arguments (a
    render sets the vehicle's pose itself, so the measures and the figures share it)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import gvfrl.evaluate  # noqa: F401 - registers the structured schemas
    import gvfrl.pipeline  # noqa: F401
    from gvfrl.config import make_env_from_config
    from gvfrl.envs import ImageEffects
    with initialize_config_dir(str(CONF), version_base="1.3"):
        pcfg = compose("pipeline", overrides=[f"+experiment={experiment}"] if experiment else [])
        c = compose("evaluate")
    for k, v in OmegaConf.to_container(pcfg.camera).items():
        OmegaConf.update(c, f"env.camera.{k}", v, merge=False)
    extra = {} if room else {"scene": None}
    return make_env_from_config(c.env, road=road, effects=ImageEffects.none(), **extra)


def figure(road_name: str, spots: list[dict], stops: list[dict], damaged, intact, experiment, show: int,
           out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    own = road_name != intact.road.name  # a damaged road: compared with its intact base
    shown = [s for s in spots if any(stops[k]["road"] == road_name for k in s["members"])][:show]
    fig = plt.figure(figsize=(4.5 + 4.6 * max(len(shown), 1), 4.6), constrained_layout=True)
    grid = fig.add_gridspec(2, 1 + 2 * max(len(shown), 1))
    ax = fig.add_subplot(grid[:, 0])
    ext = [damaged.x0, damaged.x0 + damaged.gray.shape[1] * damaged.res,
           damaged.y1 - damaged.gray.shape[0] * damaged.res, damaged.y1]
    ax.imshow(damaged.gray, cmap="gray", extent=ext, vmin=0, vmax=255)
    for st in stops:
        j = departure(st["trace"])
        x, y = st["trace"]["x"][j], st["trace"]["y"][j]
        ax.plot(x, y, "o" if st["road"] == road_name else "s", ms=6, mfc="none" if st["road"] != road_name else None,
                color="tab:red" if st["direction"] == "ccw" else "tab:cyan")
    for i, sp in enumerate(shown):
        ax.annotate(str(i + 1), (sp["x"], sp["y"]), color="yellow", fontsize=12, weight="bold")
    others = sorted({st["road"] for st in stops} - {road_name})
    other = f";\nhollow squares: on {', '.join(others)}" if others else ""
    ax.set_title(f"{road_name}: where stopped runs\nleft the centre (red CCW, cyan CW{other})", fontsize=8)
    pts = intact.road.points
    ax.set_xlim(pts[:, 0].min() - 0.8, pts[:, 0].max() + 0.8)
    ax.set_ylim(pts[:, 1].min() - 0.8, pts[:, 1].max() + 0.8)
    ax.set_xticks([]), ax.set_yticks([])
    if shown:  # the road as driven, beside its intact base (or, for an intact road, without its room)
        env_d = _clean_env(road_name, experiment)
        env_i = _clean_env(intact.road.name, experiment, room=own)
        ref = intact.road.name if own else f"{road_name} without the room"
    for i, sp in enumerate(shown):
        st = example([stops[k] for k in sp["members"] if stops[k]["road"] == road_name])
        tr = st["trace"]
        j_dep = departure(tr)
        travelled = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tr["x"]), np.diff(tr["y"])))])
        j_early = int(np.searchsorted(travelled, travelled[j_dep] - EARLY_M))
        for r, (j, when) in enumerate(((j_early, f"{EARLY_M:g} m before leaving"), (j_dep, "leaving the centre"))):
            pose = (tr["x"][j], tr["y"][j], tr["yaw"][j])
            for c, (env, what) in enumerate(((env_d, road_name), (env_i, ref))):
                a = fig.add_subplot(grid[r, 1 + 2 * i + c])
                a.imshow(_render(env, pose), cmap="gray", vmin=0, vmax=255)
                a.set_xticks([]), a.set_yticks([])
                a.set_title(f"spot {i + 1}, {what}: {when}\n{st['run'].split('__')[0]}, "
                            f"{tr['t'][-1] - tr['t'][j]:.1f} s before the stop", fontsize=7)
    import io

    from PIL import Image
    buf = io.BytesIO()
    fig.savefig(buf, dpi=72)
    plt.close(fig)
    buf.seek(0)  # gray images and a few marker colours: a 96-colour palette keeps them, at a third of the size
    Image.open(buf).convert("RGB").quantize(colors=96, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", help="evaluation folders holding summary.csv and runs/")
    ap.add_argument("--roads", default=None, help="comma-separated roads to report (default: every road with stops)")
    ap.add_argument("--radius", type=float, default=0.5, help="stops closer than this along the road share a spot (m)")
    ap.add_argument("--window", type=float, default=1.0, help="road before a spot whose damage is measured (m)")
    ap.add_argument("--experiment", default="results_skyline", help="the camera of the figure's renders")
    ap.add_argument("--png", default=None, help="folder for one figure per damaged road")
    ap.add_argument("--show", type=int, default=2, help="spots shown in a figure")
    args = ap.parse_args()

    from gvfrl.sim.worlds import load_world

    stops = read_stops(args.folders)
    by_base = defaultdict(list)
    for st in stops:
        by_base[st["base_road"]].append(st)
    wanted = set(args.roads.split(",")) if args.roads else None
    for base, group in sorted(by_base.items()):
        names = sorted({st["road"] for st in group})
        if wanted and not wanted & (set(names) | {base}):
            continue
        intact = load_world("jackal", base)
        worlds = {n: load_world("jackal", n) for n in names}
        damages = {n: Damage(worlds[n], intact, args.window) for n in names if n != base}
        for st in group:
            st["s_file"] = place(st, intact.road)
        length = intact.road.length
        spots = []
        for g in cluster([st["s_file"] for st in group], length, args.radius):
            members = [group[i] for i in g]
            s0 = float(np.angle(np.mean(np.exp(2j * np.pi * np.array([m["s_file"] for m in members]) / length)))
                       / (2 * np.pi) % 1.0 * length)
            p, _ = intact.road.point_at(s0)
            damaged_members = [m for m in members if m["road"] != base]
            sp = {"s_m": round(s0, 2), "x": round(float(p[0]), 2), "y": round(float(p[1]), 2),
                  "stops": len(members), "damaged_stops": len(damaged_members),
                  "intact_stops": len(members) - len(damaged_members),
                  "directions": dict(sorted(_count(m["direction"] for m in members).items())),
                  "speeds": dict(sorted(_count(f"{m['max_speed']:g}" for m in members).items())),
                  "folders": dict(sorted(_count(m["folder"] for m in members).items())),
                  "members": g}
            sp["corner_before"] = {d: corner_before(intact.road, s0, d, args.window) for d in sp["directions"]}
            for n in names:
                if n != base:
                    sp[f"damage_before:{n}"] = {d: damages[n].rank(s0, d) for d in sp["directions"]}
            spots.append(sp)
        spots.sort(key=lambda sp: (-sp["stops"], sp["s_m"]))
        table = corner_table(intact.road, group, base, damages)
        cells = [row[d] for row in table for d in ("ccw", "cw")]
        assoc = {}
        for n in damages:
            for key in ("tape_lost_cm2", "stray_cm2"):
                assoc[f"{n}:stops~{key}"] = spearman([c["damaged_stops"] for c in cells],
                                                     [c[f"damage:{n}"][key] for c in cells])
        at_corners = sum(c["damaged_stops"] + c["intact_stops"] for c in cells)
        seen = {}
        env_i, env_b = _clean_env(base, args.experiment), _clean_env(base, args.experiment, room=False)
        for n in names:
            mine = [st for st in group if st["road"] == n]
            env_n = env_i if n == base else _clean_env(n, args.experiment)
            seen[n] = visibility(mine, intact.road, env_n, env_i, env_b)
        total = len(group)
        top = spots[0]["stops"] if spots else 0
        print(json.dumps({"name": "stop_spots", "base_road": base, "roads": names, "stops": total,
                          "spots": len(spots), "largest_spot_share": round(top / total, 3) if total else None,
                          "in_three_largest": sum(sp["stops"] for sp in spots[:3]),
                          "road_length_m": round(length, 2), "at_corners": at_corners,
                          "spearman_over_corners": assoc, "tape_in_view": seen, "corners": table,
                          "spot_list": [{k: v for k, v in sp.items() if k != "members"} for sp in spots]}))
        if args.png:
            out = Path(args.png)
            out.mkdir(parents=True, exist_ok=True)
            for n in names:
                figure(n, spots, group, worlds.get(n, intact), intact, args.experiment, args.show, out / f"{n}.png")


def _count(items) -> dict:
    out: dict = defaultdict(int)
    for it in items:
        out[it] += 1
    return dict(out)


if __name__ == "__main__":
    main()
