"""Throughput of online GVF-DDPG on this CPU against the plain TorchRL DDPG-example pattern.

Prints one JSON line per figure:

* ``env_fps_collector_<N>env``: frames/s of the training collector
  (``torchrl.collectors.Collector``, ``frames_per_batch = N``, psi + actor + OU policy,
  channels_last, ``trust_policy``) over ``N`` TORCS-like envs stepped in the training process
  as one batched env (:class:`gvfrl.envs.BatchedGymEnv`, ``algo.num_envs = N``); baseline =
  the sota-implementations/ddpg pattern with ``env_per_collector = N``:
  ``ParallelEnv(N, EnvCreator(GymWrapper(env)), serial_for_single=True)`` + InitTracker and
  ``Collector(env, policy)`` with its defaults, NCHW networks (the example's other env
  transforms, StepCounter, DoubleToFloat and RewardSum, are left out: a lighter baseline).
  N = 1 (the paper's one env and the example's default) and N = 8;
  ``env_fps_collector_8env_vs_serialenv``: the same baseline with TorchRL's in-process
  ``SerialEnv(8)`` instead of processes. ``env_fps_collector_1env_vs_bare_env``: ours at N = 1
  against the bare gymnasium env stepped with a constant action (the share of the
  simulator's speed left after policy and collector).
* ``gvf_ddpg_updates_per_s``: one full GVF-DDPG update (GVF TD step on a rho batch,
  discriminator step, DDPG step, soft target update) as :meth:`OnlineDDPGAgent.update` runs it;
  baseline = the same networks and losses driven the way sota-implementations/ddpg/ddpg.py
  drives them: eager, contiguous (NCHW) convolutions, default for-loop Adam, a cloned
  TensorDict batch, separate critic then actor backward passes, ``.item()`` per loss, and
  psi(s), psi(s') computed by two separate predictor calls. Target: ratio >= 1.5.
* ``ddpg_image_updates_per_s``: the same comparison for DDPG-Image.
* ``*_updates_per_s_bf16``: ours with ``algo.precision=bf16`` (convolutions under bfloat16
  autocast) against the same float32 baseline.

Options: ``--batch`` (default 128, the batch of the runs), ``--updates`` (default 10 alternated rounds after 2 warm-up, fastest kept),
``--frames`` (collector frames, default 60), ``--light`` (light conv channels), ``--threads``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from omegaconf import OmegaConf

from gvfrl.agents.ddpg import OnlineDDPGAgent
from gvfrl.agents.ddpg_config import DDPGAlgoConfig
from gvfrl.agents.ddpg_networks import psi_from_phi
from gvfrl.agents.online import make_online_env
from gvfrl.config import TorcsEnvConfig, make_env_from_config
from gvfrl.data.replay import TransitionReplay
from torchrl.collectors import Collector
from torchrl.objectives import SoftUpdate
from tensordict import TensorDict


def emit(name, value, unit, baseline=None):
    rec = {"name": name, "value": round(value, 3), "unit": unit}
    if baseline is not None:
        rec.update(baseline=round(baseline, 3), ratio=round(value / baseline, 3))
    print(json.dumps(rec), flush=True)


def fake_transitions(n, lowdim=False, seed=0):
    g = torch.Generator().manual_seed(seed)

    def obs():
        d = {"pixels": torch.randint(0, 256, (n, 1, 64, 128), dtype=torch.uint8, generator=g),
             "speed": 100 * torch.rand(n, 1, generator=g), "last_action": 2 * torch.rand(n, 2, generator=g) - 1}
        if lowdim:
            d["lowdim"] = torch.rand(n, 2, generator=g) - 0.5
        return d

    nxt = obs()
    nxt.update(cumulant=torch.rand(n, 2, generator=g) - 0.5, reward=torch.rand(n, 1, generator=g),
               done=torch.zeros(n, 1, dtype=torch.bool), terminated=torch.zeros(n, 1, dtype=torch.bool))
    return TensorDict({**obs(), "action": 1.8 * torch.rand(n, 2, generator=g) - 0.9,
                       "next": TensorDict(nxt, [n])}, [n])


def build(agent_name, fast, args, precision="fp32"):
    cfg = OmegaConf.structured(DDPGAlgoConfig(agent=agent_name, batch_size=args.batch, warmup=args.batch,
                                              capacity=1024, light=args.light, channels_last=fast, fused_adam=fast,
                                              precision=precision))
    torch.manual_seed(0)
    agent = OnlineDDPGAgent(cfg, 100.0)
    if not fast:  # the sota script's target updater (ours: FusedSoftUpdate)
        agent.target_updater = SoftUpdate(agent.ddpg_loss, tau=cfg.target_update_rate)
    replay = TransitionReplay(1024, importance=agent.importance(), generator=torch.Generator().manual_seed(0))
    data = fake_transitions(512, lowdim=agent_name == "ddpg_lowdim")
    if not agent.is_gvf:
        data.set("rho", torch.ones(512))
    replay.extend(data)
    return agent, replay


def baseline_update(agent: OnlineDDPGAgent, replay: TransitionReplay):
    """The sota-implementations/ddpg update pattern on the same networks (see module doc)."""
    cfg = agent.cfg
    if agent.is_gvf:
        agent.gvf_loss.rho_bar = replay.rho_bar
        gout = agent.gvf_loss(replay.sample(cfg.batch_size, "rho").clone())
        agent.gvf_optim.zero_grad()
        gout["loss_gvf"].backward()
        agent.gvf_optim.step()
        gout["loss_gvf"].item()
        bout = agent.behavior_loss(replay.sample(cfg.batch_size, "uniform").clone())
        agent.behavior_optim.zero_grad()
        bout["loss_behavior"].backward()
        agent.behavior_optim.step()
        bout["loss_behavior"].item()
    batch = replay.sample(cfg.batch_size, "uniform").clone()
    if agent.is_gvf:
        with torch.no_grad():
            nxt = batch.get("next")
            for td in (batch, nxt):
                phi = agent.predictor(td.select("pixels", "speed", "last_action").clone()).get("phi")
                td.set("psi", psi_from_phi(phi, td.get("last_action"), td.get("speed"), agent.speed_scale))
    batch = agent.ddpg_batch(batch) if not agent.is_gvf else TensorDict(
        {"psi": batch["psi"], "action": batch["action"],
         "next": batch.get("next").select("psi", "reward", "done", "terminated")}, batch.shape)
    q_loss, *_ = agent.ddpg_loss.loss_value(batch)
    agent.critic_optim.zero_grad()
    q_loss.backward()
    agent.critic_optim.step()
    actor_loss, *_ = agent.ddpg_loss.loss_actor(batch)
    agent.actor_optim.zero_grad()
    actor_loss.backward()
    agent.actor_optim.step()
    q_loss.item(), actor_loss.item()
    agent.target_updater.step()


def best_rates(fns, n_warm, rounds):
    """Updates/s of each function from its fastest update, the functions alternated round by
    round so that a noisy shared CPU loads them alike (as bench_gvf)."""
    for fn in fns:
        for _ in range(n_warm):
            fn()
    best = [float("inf")] * len(fns)
    for _ in range(rounds):
        for k, fn in enumerate(fns):
            t = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return [1.0 / b for b in best]


def bench_updates(agent_name, args):
    fast_agent, fast_rb = build(agent_name, True, args)
    base_agent, base_rb = build(agent_name, False, args)
    bf_agent, bf_rb = build(agent_name, True, args, precision="bf16")
    fast, base, bf16 = best_rates([lambda: fast_agent.update(fast_rb), lambda: baseline_update(base_agent, base_rb),
                                   lambda: bf_agent.update(bf_rb)], 2, args.updates)
    emit(f"{agent_name}_updates_per_s", fast, "updates/s", base)
    emit(f"{agent_name}_updates_per_s_bf16", bf16, "updates/s", base)


def _collector_fps(collector, frames):
    it = iter(collector)
    for _ in range(10):
        next(it)
    n = 0
    t = time.perf_counter()
    while n < frames:
        n += next(it).numel()
    fps = n / (time.perf_counter() - t)
    collector.shutdown()
    return fps


def _sota_env(env_container: dict):
    """One GymWrapper env as the sota example's ``env_maker`` builds it (picklable for spawn)."""
    from gvfrl.agents.online import CumulantObservation
    from torchrl.envs import GymWrapper
    env_cfg = OmegaConf.merge(OmegaConf.structured(TorcsEnvConfig), env_container)
    return GymWrapper(CumulantObservation(make_env_from_config(env_cfg)))


def bench_collector(args):
    import functools

    from torchrl.envs import EnvCreator, InitTracker, ParallelEnv, SerialEnv, TransformedEnv

    env_cfg = OmegaConf.structured(TorcsEnvConfig(roads=["dirt-2"]))
    raw = make_env_from_config(env_cfg)
    raw.reset(seed=0)
    a = np.zeros(2, np.float32)
    t = time.perf_counter()
    for _ in range(args.frames):
        *_, term, trunc, _ = raw.step(a)
        if term or trunc:
            raw.reset()
    raw_fps = args.frames / (time.perf_counter() - t)
    container = OmegaConf.to_container(env_cfg)
    for n in (1, 8):
        rates = {}
        frames = args.frames * n
        sides = ("ours", "sota", "serial") if n > 1 else ("ours", "sota")
        for side in sides * 2:  # alternated, best kept
            fast = side == "ours"
            torch.set_num_threads(args.threads)  # ParallelEnv's shutdown changes the count
            torch.manual_seed(0)
            agent = OnlineDDPGAgent(OmegaConf.structured(DDPGAlgoConfig(light=args.light, channels_last=fast)), 100.0)
            if fast:  # the training collector (gvfrl.agents.ddpg, algo.num_envs = n)
                env = make_online_env(env_cfg, seed=0, num_envs=n)
                kw = dict(trust_policy=True)
            elif side == "sota":  # sota-implementations/ddpg: ParallelEnv(env_per_collector) + Collector(env, policy)
                env = TransformedEnv(ParallelEnv(n, EnvCreator(functools.partial(_sota_env, container)),
                                                 serial_for_single=True, num_threads=args.threads),
                                     InitTracker())
                env.set_seed(0)
                kw = {}
            else:  # the same with TorchRL's in-process batched env (no processes)
                env = TransformedEnv(SerialEnv(n, EnvCreator(functools.partial(_sota_env, container))),
                                     InitTracker())
                env.set_seed(0)
                kw = {}
            policy = agent.exploration_policy(env.action_spec)
            fps = _collector_fps(Collector(env, policy, frames_per_batch=n, total_frames=10**9, **kw),
                                 frames)
            if not env.is_closed:
                env.close()
            rates[side] = max(rates.get(side, 0.0), fps)
        torch.set_num_threads(args.threads)
        emit(f"env_fps_collector_{n}env", rates["ours"], "frames/s", rates["sota"])
        if n > 1:
            emit(f"env_fps_collector_{n}env_vs_serialenv", rates["ours"], "frames/s", rates["serial"])
        if n == 1:
            emit("env_fps_collector_1env_vs_bare_env", rates["ours"], "frames/s", raw_fps)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--updates", type=int, default=10, help="alternated rounds (fastest update kept)")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--light", action="store_true")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--only", choices=["collector", "updates"], default=None, help="run one half")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.only != "updates":
        bench_collector(args)
    if args.only != "collector":
        bench_updates("gvf_ddpg", args)
        bench_updates("ddpg_image", args)


if __name__ == "__main__":
    main()
