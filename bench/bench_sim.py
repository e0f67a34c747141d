"""Simulator speed: env steps/s with image observations (both worlds) against highway-env's
lane-keeping-v0 with an 84x84 grayscale image observation, full-HD frames rendered and
JPEG-encoded per second on one core, and the first reset of a new env on each road: texture
built (cold, empty disk cache), read from the disk cache, or in memory (times: ``ratio`` is
the speed-up, cold time / this time; the cold build is the baseline, in the same run).

Prints one JSON line per figure. Usage: python bench/bench_sim.py [--steps N]
[--only steps|first_reset]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402

cv2.setNumThreads(1)


def emit(**kw):
    print(json.dumps(kw), flush=True)


def steps_per_second(env, policy, n: int) -> float:
    obs, info = env.reset(seed=0)
    for _ in range(20):  # warm up
        obs, r, term, trunc, info = env.step(policy(obs, info))
    t0 = time.perf_counter()
    for _ in range(n):
        obs, r, term, trunc, info = env.step(policy(obs, info))
        if term or trunc:
            obs, info = env.reset()
    return n / (time.perf_counter() - t0)


def make_ours(world: str, sampling: str, plain: bool = False):
    import gymnasium as gym
    import gvfrl.envs  # noqa: F401
    from gvfrl.sim.controllers import CarPurePursuit, PurePursuit
    if world == "jackal":
        kw = {}
        if plain:  # the conditions of issue 13 off: no room, the former effects
            from gvfrl.envs import ImageEffects
            kw = dict(scene=None, effects=ImageEffects())
        env = gym.make("gvfrl/JackalLane-v0", road="rectangle_round", policy_sampling=sampling,
                       **kw)
        ctrl = PurePursuit(env.unwrapped.road.points, speed=0.4)
    else:
        env = gym.make("gvfrl/TorcsLike-v0", roads=["g-track-1"], policy_sampling=sampling)
        ctrl = CarPurePursuit(env.unwrapped.sim.road.points)
    env.reset(seed=0)
    return env, (lambda o, i: ctrl.act(*i["pose"]))


def ours(world: str, n: int, sampling: str, plain: bool = False) -> float:
    env, policy = make_ours(world, sampling, plain)
    return steps_per_second(env, policy, n)


def conditions_cost(rounds: int, chunk: int) -> tuple[float, float]:
    """Steps/s (thread CPU time, best chunk) of the Jackal env with its conditions off and
    on, measured in interleaved chunks."""
    envs = {k: make_ours("jackal", "nearest", plain=k == "plain") for k in ("plain", "full")}
    state, best = {}, {k: float("inf") for k in envs}
    for k, (env, policy) in envs.items():
        obs, info = env.reset(seed=0)
        for _ in range(50):  # warm up (the shadow masks are stored on first use)
            obs, r, term, trunc, info = env.step(policy(obs, info))
        state[k] = (obs, info)
    for _ in range(rounds):
        for k, (env, policy) in envs.items():
            obs, info = state[k]
            t0 = time.thread_time()
            for _ in range(chunk):
                obs, r, term, trunc, info = env.step(policy(obs, info))
                if term or trunc:
                    obs, info = env.reset()
            best[k] = min(best[k], (time.thread_time() - t0) / chunk)
            state[k] = (obs, info)
    return 1.0 / best["plain"], 1.0 / best["full"]


def render_mad(world: str, sampling: str, frames: int = 8) -> float:
    """Mean |policy image - preprocess(sensor frame)| (gray levels) along a drive: how far
    the fast policy render is from the appendix's preprocessing of the full frame."""
    import numpy as np
    from gvfrl.sim.camera import preprocess
    env, policy = make_ours(world, sampling)
    sim = env.unwrapped.sim
    obs, info = env.reset(seed=1)
    mads = []
    for k in range(frames * 5):
        obs, r, term, trunc, info = env.step(policy(obs, info))
        if k % 5 == 4:
            state = sim.rng.bit_generator.state  # same noise draw for both renders
            frame = sim.render_sensor()
            sim.rng.bit_generator.state = state
            direct = sim.render_policy()
            mads.append(np.abs(preprocess(frame, sim.crop).astype(float) - direct).mean())
    return float(np.mean(mads))


def highway(n: int) -> float:
    import gymnasium as gym
    import highway_env  # noqa: F401
    env = gym.make("lane-keeping-v0")
    env.unwrapped.configure({"observation": {
        "type": "GrayscaleObservation", "observation_shape": (84, 84), "stack_size": 1,
        "weights": [0.2989, 0.587, 0.114], "scaling": 7}})
    env.unwrapped.render_mode = "rgb_array"
    env.reset(seed=0)
    return steps_per_second(env, lambda o, i: env.action_space.sample(), n)


def fullhd_jpeg(n: int) -> float:
    from gvfrl.envs import JackalLaneEnv
    from gvfrl.sim.controllers import PurePursuit
    env = JackalLaneEnv(road="complex-D")
    obs, info = env.reset(seed=0)
    ctrl = PurePursuit(env.road.points, speed=0.4)
    env.sim.render_sensor()
    t0 = time.perf_counter()
    for _ in range(n):
        env.sim.step(ctrl.act(*env.sim.pose))
        ok, buf = cv2.imencode(".jpg", env.sim.render_sensor(), [cv2.IMWRITE_JPEG_QUALITY, 90])
    return n / (time.perf_counter() - t0)


def _new_env(world: str, road: str):
    from gvfrl.envs import JackalLaneEnv, TorcsLikeEnv
    return JackalLaneEnv(road=road) if world == "jackal" else TorcsLikeEnv(roads=[road])


def first_reset_ms(world: str, road: str) -> float:
    """ms from constructing a new env on ``road`` to its first observation."""
    t0 = time.perf_counter()
    _new_env(world, road).reset(seed=0)
    return (time.perf_counter() - t0) * 1e3


def first_resets(world: str) -> None:
    """The first reset of a new env on each training road with the texture built (cold),
    read from the disk cache (a new process after another built it), or in memory (another
    env of the process built it); and a reset of a used env that has driven the road."""
    from gvfrl.sim.worlds import CACHE_DIR_ENV, _load_world_cached, list_roads
    roads = list_roads(world, "train")
    saved = os.environ.get(CACHE_DIR_ENV)
    with tempfile.TemporaryDirectory() as d:
        os.environ[CACHE_DIR_ENV] = d  # an empty disk cache of this run
        try:
            times = {}
            for mode in ("cold", "disk", "memory"):
                if mode != "memory":
                    _load_world_cached.cache_clear()
                times[mode] = [first_reset_ms(world, r) for r in roads]
            env = _new_env(world, roads[0])
            env.reset(seed=0)
            t0 = time.perf_counter()
            for _ in range(50):
                env.reset()
            times["used_env"] = [(time.perf_counter() - t0) / 50 * 1e3]
        finally:
            _load_world_cached.cache_clear()
            if saved is None:
                os.environ.pop(CACHE_DIR_ENV, None)
            else:
                os.environ[CACHE_DIR_ENV] = saved
    cold = statistics.mean(times["cold"])
    for mode, ts in times.items():
        v = statistics.mean(ts)
        emit(name=f"first_reset_ms_{world}_{mode}" if mode != "used_env" else f"reset_ms_{world}_used_env",
             value=round(v, 2), unit="ms", baseline=round(cold, 2),
             baseline_name="first reset, texture built (cold)", ratio=round(cold / v, 1),
             roads=len(ts) if mode != "used_env" else 1, min_ms=round(min(ts), 2),
             max_ms=round(max(ts), 2))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--only", choices=("steps", "first_reset"), default=None)
    args = ap.parse_args()
    if args.only != "steps":
        for world in ("torcs", "jackal"):
            first_resets(world)
    if args.only == "first_reset":
        return
    try:
        base = highway(max(args.steps // 10, 100))
    except ImportError:
        base = None
    # the Jackal with the simulator's conditions (room, shadow, glare, blur, exposure; the
    # default) against the same env with them off: interleaved chunks of 100 steps, each
    # timed on this thread's CPU clock, the best chunk of each (on a shared machine the
    # least disturbed one; the chunks carry on along the road, so they cover whole laps)
    plain, full = conditions_cost(60, 100)
    emit(name="env_steps_per_s_jackal_conditions", value=round(full, 1), unit="steps/s",
         target=5000, baseline=round(plain, 1), baseline_name="jackal, conditions off",
         ratio=round(full / plain, 3), clock="thread_time, best of 60 chunks of 100 steps")
    for world in ("jackal", "torcs"):
        for sampling in ("nearest", "linear"):
            v = ours(world, args.steps, sampling)
            rec = dict(name=f"env_steps_per_s_{world}" + ("" if sampling == "nearest"
                                                          else "_linear"),
                       value=round(v, 1), unit="steps/s", target=5000, policy_sampling=sampling,
                       supersample=2, render_mad=round(render_mad(world, sampling), 2))
            if base:
                rec.update(baseline=round(base, 1), baseline_name="highway-env lane-keeping-v0 "
                           "84x84 gray", ratio=round(v / base, 2))
            emit(**rec)
    emit(name="fullhd_render_jpeg_per_s_per_core", value=round(fullhd_jpeg(args.frames), 1),
         unit="frames/s", target=50)


if __name__ == "__main__":
    main()
