"""GPU figures of every learner (issue: the paper's scale in hours on one GPU).

One JSON line per figure (name, value, unit, baseline, ratio, device_name, torch, cuda), each
with its same-device baseline measured in the same run, plus ``profile_*.txt`` (the profiler's
top kernels / ops) and ``figures.jsonl`` under ``--out``. Runs on the CPU too (``--device
cpu``: the same lines, CUDA-graph variants reported as skipped), so the script is dry-run
before GPU minutes are spent.

    python bench/bench_gpu.py --device cuda --out $OUT            # ~8 min on one H100
    python bench/bench_gpu.py --device cpu --quick --out /tmp/g   # the CPU dry run

Figures:
* ``gvf_update_*``: GVF + discriminator updates/s (GVFTrainer, device-resident replay),
  eager / compile / compile + CUDA graphs, fp32 / bf16. Baseline: the TorchRL sota pattern on
  the same device (host ``LazyMemmapStorage`` of whole transitions, ``rb.sample(128).to(device)``
  each step, the same losses, eager).
* ``bcq_psi_*``: BCQ on psi (11-dim), batch 128, 10 action samples, the psi table on the device;
  baseline: the eager update fed from the host.
* ``e2e_bcq_*``: E2E-BCQ on 1x60x120 images (host gather, copied per batch).
* ``ddpg_update_*``: GVF-DDPG and DDPG-Image updates/s (replay on the device).
* ``collector_frames_per_s_*envs``: 8 and 32 batched TORCS-like envs on the CPU, policy on the device.
* ``replay_batches_per_s_*``: rho-drawn batches (s and s' images) from the device-resident buffer
  and from the host memmap with pinned copies.
* ``projection_*``: the paper's Jackal pipeline and the TORCS sweep in hours, from the rates.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from tensordict import TensorDict  # noqa: E402

H, W, B = 60, 120, 128
OUT: Path | None = None
DEVICE = torch.device("cpu")


def _meta() -> dict:
    name = torch.cuda.get_device_name(DEVICE) if DEVICE.type == "cuda" else "cpu"
    return {"device_name": name, "torch": torch.__version__, "cuda": torch.version.cuda}


def emit(name, value, unit, baseline=None, **extra):
    rec = {"name": name, "value": None if value is None else round(value, 3), "unit": unit}
    if baseline is not None and value is not None:
        rec.update(baseline=round(baseline, 3), ratio=round(value / baseline, 3))
    rec.update(extra)
    rec.update(_meta())
    line = json.dumps(rec)
    print(line, flush=True)
    if OUT is not None:
        with open(OUT / "figures.jsonl", "a") as f:
            f.write(line + "\n")
    return rec


def sync():
    if DEVICE.type == "cuda":
        torch.cuda.synchronize(DEVICE)


def rate(step, seconds: float, warmup: int = 3) -> float:
    for _ in range(warmup):
        step()
    sync()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    sync()
    return n / (time.perf_counter() - t0)


def profile(name: str, step, steps: int = 10) -> None:
    """Top ops by self device (or CPU) time over ``steps`` steps, and launches per step."""
    from torch.profiler import ProfilerActivity, profile as tprofile
    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if DEVICE.type == "cuda" else [])
    step()
    sync()
    with tprofile(activities=acts) as prof:
        for _ in range(steps):
            step()
        sync()
    key = "self_cuda_time_total" if DEVICE.type == "cuda" else "self_cpu_time_total"
    table = prof.key_averages().table(sort_by=key, row_limit=25)
    avgs = prof.key_averages()
    launches = sum(e.count for e in avgs if "LaunchKernel" in e.key or "cudaGraphLaunch" in e.key)
    syncs = sum(e.count for e in avgs if "Synchronize" in e.key or "Memcpy DtoH" in e.key
                or "cudaMemcpyAsync" in e.key)
    device_us = sum(getattr(e, "self_device_time_total", 0) or 0 for e in avgs) if DEVICE.type == "cuda" else 0
    summary = {"name": name, "steps": steps, "kernel_launches_per_step": launches / steps,
               "syncs_or_copies_per_step": syncs / steps, "device_time_ms_per_step": device_us / steps / 1e3}
    if OUT is not None:
        (OUT / f"profile_{name}.txt").write_text(json.dumps(summary) + "\n\n" + table)
    print(json.dumps({"profile": summary}), flush=True)


# ------------------------------------------------------------------ GVF
def gvf_dataset(rows: int, tmp: Path):
    from gvfrl.data.synthetic import make_synthetic_dataset
    return make_synthetic_dataset(rows, H, W, n_bags=4, seed=0, path=tmp / "gvf_ds")


def gvf_ours(ds, light: bool, compile: bool, cudagraphs: bool, precision: str):
    from gvfrl.gvf import GVFTrainConfig, GVFTrainer
    n = ds.shape[0]
    cfg = GVFTrainConfig(capacity=n, warmup=n // 2, batch_size=B, total_updates=10**9, light=light,
                         precision=precision, log_every=10**6, checkpoint_every=0)
    tr = GVFTrainer.offline(cfg, ds, device=DEVICE, compile=compile, cudagraphs=cudagraphs,
                            replay_storage="device")
    return tr.train_step


def gvf_sota(ds, light: bool):
    """The TorchRL sota pattern: whole transitions in a host memmap, sampled and moved each step."""
    from torchrl.data import LazyMemmapStorage, PrioritizedSampler, TensorDictReplayBuffer
    from gvfrl.gvf.policies import UniformBox
    from gvfrl.modules import make_behavior_discriminator, make_gvf_predictor
    from gvfrl.objectives import BehaviorLoss, GVFLoss
    n = ds.shape[0] - 1
    pred = make_gvf_predictor(H, W, 8, light=light).to(DEVICE)
    disc = make_behavior_discriminator(H, W, light=light).to(DEVICE)
    gl = GVFLoss(pred, gammas=[0.0, 0.5, 0.9, 0.95], correction="resampling")
    bl = BehaviorLoss(disc, UniformBox.jackal())
    og, ob = torch.optim.Adam(gl.parameters(), 1e-4), torch.optim.Adam(bl.parameters(), 1e-4)
    tmp = Path(tempfile.mkdtemp(prefix="sota_", dir="/tmp"))
    rb = TensorDictReplayBuffer(storage=LazyMemmapStorage(n, scratch_dir=tmp), priority_key="rho",
                                sampler=PrioritizedSampler(n, alpha=1.0, beta=0.0, device="cpu"))
    z = torch.zeros(n, 1, dtype=torch.bool)
    rb.extend(TensorDict({"pixels": ds["pixels"][:-1], "speed": ds["speed"][:-1, None],
                          "last_action": ds["last_action"][:-1], "action": ds["action"][:-1],
                          "rho": torch.rand(n) + 0.1,
                          "next": {"pixels": ds["pixels"][1:], "speed": ds["speed"][1:, None],
                                   "last_action": ds["last_action"][1:],
                                   "cumulant": torch.stack([ds["alpha"][1:], ds["beta"][1:]], -1),
                                   "terminated": z, "done": z}}, [n]))

    def step():
        batch = rb.sample(B).to(DEVICE)
        gl.rho_bar = 1.0
        out = gl(batch)
        og.zero_grad()
        out["loss_gvf"].backward()
        og.step()
        bout = bl(rb.sample(B).exclude("next").to(DEVICE))
        ob.zero_grad()
        bout["loss_behavior"].backward()
        ob.step()
    return step


def run_variants(name: str, key: str, variants: str, make_step, base, rates: dict, args) -> None:
    """Times ``make_step(compile, cudagraphs, precision)`` for each ``<mode>_<precision>``
    variant (mode eager | compile | cudagraphs); CUDA graphs are reported skipped off CUDA.
    ``base`` None: the first variant is the baseline."""
    for variant in variants.split(","):
        mode, precision = variant.split("_")
        if mode == "cudagraphs" and DEVICE.type != "cuda":
            emit(f"{name}_{variant}", None, "updates/s", skipped="CUDA graphs need CUDA")
            continue
        t0 = time.perf_counter()
        step = make_step(mode in ("compile", "cudagraphs"), mode == "cudagraphs", precision)
        r = rate(step, args.seconds, warmup=8 if mode != "eager" else 3)
        rates[f"{key}_{variant}"] = r
        base = r if base is None else base
        emit(f"{name}_{variant}", r, "updates/s", base, setup_s=round(time.perf_counter() - t0, 1))
        if variant in ("eager_fp32", args.profile_variant):
            profile(f"{name}_{variant}", step)


def bench_gvf(args, tmp: Path, rates: dict) -> None:
    ds = gvf_dataset(args.gvf_rows, tmp)
    label = "light" if args.quick else "paper"
    light = args.quick
    base = rate(gvf_sota(ds, light), args.seconds)
    emit(f"gvf_update_{label}_sota_baseline", base, "updates/s")
    run_variants(f"gvf_update_{label}", "gvf", args.gvf_variants,
                 lambda c, g, p: gvf_ours(ds, light, c, g, p), base, rates, args)


# ------------------------------------------------------------------ BCQ
class PsiOnDevice:
    def __init__(self, device, n=100_000):
        g = torch.Generator().manual_seed(0)
        self.psi = torch.randn(n, 11, generator=g).to(device)
        self.action = (torch.rand(n, 2, generator=g) * torch.tensor([3.0, 0.5]) + torch.tensor([-1.5, 0.1])).to(device)
        self.reward = torch.randn(n, 1, generator=g).to(device)
        self.generator = torch.Generator(device=device).manual_seed(0)
        self.device = device

    def sample(self, b):
        i = torch.randint(self.psi.shape[0] - 1, (b,), generator=self.generator, device=self.device)
        z = torch.zeros(b, 1, dtype=torch.bool, device=self.device)
        return TensorDict({"psi": self.psi[i], "action": self.action[i],
                           "next": {"psi": self.psi[i + 1], "reward": self.reward[i], "done": z, "terminated": z}},
                          [b], device=self.device)


def bench_bcq(args, rates: dict) -> None:
    from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer
    cfg = dict(total_updates=10**9, log_every=10**6, checkpoint_every=0)
    base_tr = BCQTrainer(BCQTrainConfig(**cfg), PsiOnDevice(torch.device("cpu")), 11, device=DEVICE)
    base = rate(base_tr.train_step, args.seconds)
    emit("bcq_psi_eager_host_fed_baseline", base, "updates/s")

    def make(c, g, p):
        return BCQTrainer(BCQTrainConfig(**cfg, precision=p), PsiOnDevice(DEVICE), 11, device=DEVICE,
                          compile=c, cudagraphs=g).train_step
    run_variants("bcq_psi", "bcq", args.bcq_variants, make, base, rates, args)


def bench_e2e(args, tmp: Path, rates: dict) -> None:
    from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer, ImageTransitions, make_e2e_extractor
    from gvfrl.data.synthetic import make_synthetic_dataset
    ds = make_synthetic_dataset(4000, H, W, n_bags=2, seed=0, path=tmp / "e2e_ds")
    cfg = dict(total_updates=10**9, log_every=10**6, checkpoint_every=0, light=args.quick)

    def make(c, g, p):
        ext = make_e2e_extractor(H, W, light=args.quick)
        return BCQTrainer(BCQTrainConfig(**cfg, precision=p), ImageTransitions(ds), ext.module.out_features,
                          feature_extractor=ext, device=DEVICE, compile=c, cudagraphs=g).train_step
    run_variants("e2e_bcq", "e2e", args.e2e_variants, make, None, rates, args)


# ------------------------------------------------------------------ DDPG
def bench_ddpg(args, rates: dict) -> None:
    from omegaconf import OmegaConf
    from gvfrl.agents.ddpg import OnlineDDPGAgent
    from gvfrl.agents.ddpg_config import DDPGAlgoConfig
    from gvfrl.data.replay import TransitionReplay
    n = 2048
    for agent_name in ("gvf_ddpg", "ddpg_image"):
        cfg = OmegaConf.structured(DDPGAlgoConfig(agent=agent_name, name=agent_name, light=args.quick))
        agent = OnlineDDPGAgent(cfg, 100.0, device=DEVICE)
        replay = TransitionReplay(n, importance=agent.importance(), device=DEVICE,
                                  generator=torch.Generator().manual_seed(0))
        g = torch.Generator().manual_seed(0)

        def obs():
            return {"pixels": torch.randint(0, 256, (n, 1, 64, 128), dtype=torch.uint8, generator=g),
                    "speed": 100 * torch.rand(n, 1, generator=g), "last_action": 2 * torch.rand(n, 2, generator=g) - 1}
        z = torch.zeros(n, 1, dtype=torch.bool)
        td = TensorDict({**obs(), "action": 1.8 * torch.rand(n, 2, generator=g) - 0.9,
                         "next": {**obs(), "cumulant": torch.rand(n, 2, generator=g) - 0.5,
                                  "reward": torch.rand(n, 1, generator=g), "done": z, "terminated": z}}, [n])
        if agent_name != "gvf_ddpg":
            td.set("rho", torch.ones(n))
        replay.extend(td.to(DEVICE))
        r = rate(lambda: agent.update(replay), args.seconds)
        rates[f"ddpg_{agent_name}"] = r
        emit(f"ddpg_update_{agent_name}", r, "updates/s")


def bench_collector(args, rates: dict) -> None:
    from omegaconf import OmegaConf
    from torchrl.collectors import Collector
    from gvfrl.agents.ddpg import OnlineDDPGAgent
    from gvfrl.agents.ddpg_config import DDPGAlgoConfig
    from gvfrl.agents.online import make_online_env
    from gvfrl.config import TorcsEnvConfig
    env_cfg = OmegaConf.structured(TorcsEnvConfig(roads=["dirt-2", "forza"]))
    cfg = OmegaConf.structured(DDPGAlgoConfig(light=args.quick))
    agent = OnlineDDPGAgent(cfg, env_cfg.max_speed_kmh, device=DEVICE)
    for n_envs in (8, 32):
        env = make_online_env(env_cfg, num_envs=n_envs, seed=0)
        policy = agent.exploration_policy(env.action_spec)
        kw = {} if DEVICE.type == "cpu" else {"env_device": "cpu", "policy_device": DEVICE, "storing_device": DEVICE}
        col = Collector(env, policy, frames_per_batch=n_envs, total_frames=-1, trust_policy=True, **kw)
        it = iter(col)
        for _ in range(3):
            next(it)
        frames, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < args.seconds:
            frames += next(it).numel()
        r = frames / (time.perf_counter() - t0)
        col.shutdown()
        rates[f"collector_{n_envs}"] = r
        emit(f"collector_frames_per_s_{n_envs}envs", r, "frames/s")


# --------------------------------------------------------------- replay
def bench_replay(args, tmp: Path, rates: dict) -> None:
    from bench_gvf import write_dataset
    from gvfrl.data import make_offline_replay
    ds = write_dataset(tmp, args.replay_rows)
    out = {}
    for storage in ("host", "device"):
        replay = make_offline_replay(ds, args.replay_rows, flip=True, storage=storage, device=DEVICE,
                                     generator=torch.Generator().manual_seed(0))
        tr = replay.transition_rows()
        vindex = replay.virtual_index(tr, torch.rand(tr.numel()) < 0.5)
        rho = torch.rand(vindex.numel()) * 5 + 0.01
        for a, b in zip(vindex.split(50_000), rho.split(50_000)):
            replay.extend(a, rho=b)
        copy = storage == "host" and DEVICE.type == "cuda"  # host batches: pinned, copied over

        def step(replay=replay, copy=copy):
            batch = replay.sample(B, "rho")
            if copy:
                batch.pin_memory().to(DEVICE, non_blocking=True)
        out[storage] = rate(step, args.seconds)
    rates["replay_device"], rates["replay_host"] = out["device"], out["host"]
    emit(f"replay_batches_per_s_device_{args.replay_rows // 1000}k", out["device"], "batches/s", out["host"])
    emit(f"replay_batches_per_s_host_pinned_{args.replay_rows // 1000}k", out["host"], "batches/s")


# ----------------------------------------------------------- projection
def projection(rates: dict) -> None:
    """Hours of the paper's scale at the best measured rates (processing: bench_process's CPU figure)."""
    def best(prefix):
        vals = [v for k, v in rates.items() if k.startswith(prefix) and v]
        return max(vals) if vals else None
    gvf, bcq, e2e = best("gvf_"), best("bcq_"), best("e2e_")
    if gvf and bcq:
        hours = 5e6 / gvf / 3600 + 5e6 / bcq / 3600 + 1.1
        emit("projection_paper_jackal_gvf_bcq_hours", hours, "h", gvf_hours=round(5e6 / gvf / 3600, 2),
             bcq_hours=round(5e6 / bcq / 3600, 2), processing_hours=1.1)
    if e2e:
        emit("projection_paper_jackal_e2e_bcq_hours", 1e7 / e2e / 3600, "h")
    coll, upd = rates.get("collector_8"), rates.get("ddpg_gvf_ddpg")
    if coll and upd:
        per_run = 1e6 / coll / 3600 + 1e6 / upd / 3600  # 1M frames, 1 update per frame, serial
        emit("projection_torcs_sweep_5x5_hours", 25 * per_run, "h", per_run_hours=round(per_run, 2))


def main() -> None:
    global OUT, DEVICE
    parser = argparse.ArgumentParser()
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--out", default="outputs/bench_gpu")
    parser.add_argument("--quick", action="store_true", help="light networks, short timings, small buffers")
    parser.add_argument("--seconds", type=float, default=None)
    parser.add_argument("--only", default="gvf,bcq,e2e,ddpg,collector,replay")
    parser.add_argument("--gvf-variants", default="eager_fp32,eager_bf16,compile_fp32,cudagraphs_fp32,cudagraphs_bf16")
    parser.add_argument("--bcq-variants", default="eager_fp32,compile_fp32,cudagraphs_fp32,cudagraphs_bf16")
    parser.add_argument("--e2e-variants", default="eager_fp32,cudagraphs_fp32")
    parser.add_argument("--profile-variant", default="cudagraphs_fp32")
    parser.add_argument("--gvf-rows", type=int, default=None)
    parser.add_argument("--replay-rows", type=int, default=None)
    args = parser.parse_args()
    from gvfrl.training import resolve_device
    DEVICE = resolve_device(args.device)
    args.seconds = args.seconds or (1.0 if args.quick else 4.0)
    args.gvf_rows = args.gvf_rows or (2000 if args.quick else 20_000)
    args.replay_rows = args.replay_rows or (20_000 if args.quick else 500_000)
    OUT = Path(args.out)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "figures.jsonl").write_text("")
    if DEVICE.type == "cpu":
        torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="bench_gpu_", dir="/tmp"))
    rates: dict = {}
    only = set(args.only.split(","))
    try:
        for name, fn in (("gvf", lambda: bench_gvf(args, tmp, rates)), ("bcq", lambda: bench_bcq(args, rates)),
                         ("e2e", lambda: bench_e2e(args, tmp, rates)), ("ddpg", lambda: bench_ddpg(args, rates)),
                         ("collector", lambda: bench_collector(args, rates)),
                         ("replay", lambda: bench_replay(args, tmp, rates))):
            if name in only:
                try:
                    fn()
                except Exception as err:  # noqa: BLE001 - one failing figure must not lose the others
                    emit(f"{name}_failed", None, "", error=f"{type(err).__name__}: {err}"[:500])
        projection(rates)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
