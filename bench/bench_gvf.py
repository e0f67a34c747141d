"""Benchmark of the GVF learning core (prints one JSON line per figure).

1. Training steps per second (one GVF update + one discriminator update, batch 128,
   60x120 gray images) for the paper-sized and the light networks: gvfrl's update
   (GVFLoss + BehaviorLoss, channels_last convolutions, fused Adam, no graph for s') against a
   straightforward eager PyTorch implementation of the same update kept here (separate
   forwards for s and s' with s' under no_grad, contiguous NCHW, default Adam), same
   architecture, same run, steps alternated, fastest step of each kept. Also gvfrl's update
   with ``precision: bf16`` (bfloat16 autocast of the network forwards, float32 weights,
   optimizer and loss arithmetic) against the same float32 baseline.
2. Replay sampling: batches of 128 per second drawn proportionally to rho from a 500k
   OfflineReplay, with s and s' gathered (pixels, speed, last_action, action, cumulant, flip)
   from a memory-mapped synthetic 500k x 1 x 60 x 120 uint8 dataset written to /tmp and
   deleted afterwards; baseline: the same indices gathered through TensorDict indexing of the
   memory-mapped dataset (``dataset[rows]``, ``dataset[rows + 1]``).

Usage: python bench/bench_gvf.py [--quick] [--rows N] [--threads T]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

from gvfrl.data import OfflineReplay
from gvfrl.gvf.policies import UniformBox
from gvfrl.modules import LIGHT_CHANNELS, PAPER_CHANNELS, make_behavior_discriminator, make_gvf_predictor
from gvfrl.modules.networks import DEFAULT_KERNELS
from gvfrl.objectives import BehaviorLoss, GVFLoss

H, W, BATCH = 60, 120, 128
GAMMAS = (0.0, 0.5, 0.9, 0.95)


def emit(name, value, unit, baseline=None):
    line = {"name": name, "value": round(value, 3), "unit": unit}
    if baseline is not None:
        line["baseline"] = round(baseline, 3)
        line["ratio"] = round(value / baseline, 3)
    print(json.dumps(line), flush=True)


# --------------------------------------------------------------- eager baseline
class PlainEncoder(nn.Module):
    def __init__(self, channels):
        super().__init__()
        layers, c_in, h, w = [], 1, H, W
        for c, k in zip(channels, DEFAULT_KERNELS):
            layers += [nn.Conv2d(c_in, c, k, stride=2, padding=k // 2), nn.ReLU()]
            c_in, h, w = c, (h + 2 * (k // 2) - k) // 2 + 1, (w + 2 * (k // 2) - k) // 2 + 1
        self.conv = nn.Sequential(*layers)
        self.out = c_in * h * w + 3

    def forward(self, pixels, speed, last_action):
        x = self.conv(pixels.float() / 255.0).flatten(1)
        return torch.cat([x, speed, last_action], -1)


class PlainGVF(nn.Module):
    def __init__(self, channels, n_phi=8):
        super().__init__()
        self.enc = PlainEncoder(channels)
        self.head = nn.Sequential(nn.Linear(self.enc.out, 512), nn.ReLU(), nn.Linear(512, 384), nn.ReLU(), nn.Linear(384, n_phi))

    def forward(self, pixels, speed, last_action):
        return self.head(self.enc(pixels, speed, last_action))


class PlainDisc(nn.Module):
    def __init__(self, channels):
        super().__init__()
        self.enc = PlainEncoder(channels)
        self.head = nn.Sequential(nn.Linear(self.enc.out + 2, 512), nn.ReLU(), nn.Linear(512, 256), nn.ReLU(), nn.Linear(256, 1))

    def forward(self, pixels, speed, last_action, action):
        return self.head(torch.cat([self.enc(pixels, speed, last_action), action], -1))


def make_baseline(channels):
    gvf, disc = PlainGVF(channels), PlainDisc(channels)
    opt_g = torch.optim.Adam(gvf.parameters(), lr=1e-4)
    opt_d = torch.optim.Adam(disc.parameters(), lr=1e-4)
    gam = torch.tensor(GAMMAS).repeat(2)
    eta = UniformBox.jackal()

    def step(td, ub):
        phi = gvf(td["pixels"], td["speed"], td["last_action"])
        with torch.no_grad():
            nxt = td["next"]
            phi1 = gvf(nxt["pixels"], nxt["speed"], nxt["last_action"])
            c = nxt["cumulant"].repeat_interleave(len(GAMMAS), dim=-1)
            y = (1 - gam) * c + gam * phi1
        loss = td["rho_bar"][0] * ((y - phi) ** 2).sum(-1).mean()
        opt_g.zero_grad()
        loss.backward()
        opt_g.step()
        n = ub.shape[0]
        idx = torch.randperm(n)[: n // 2]
        action = ub["action"].clone()
        action[idx] = eta.sample((n // 2,))
        label = torch.ones(n)
        label[idx] = 0
        logit = disc(ub["pixels"], ub["speed"], ub["last_action"], action).squeeze(-1)
        bl = nn.functional.binary_cross_entropy_with_logits(logit, label)
        opt_d.zero_grad()
        bl.backward()
        opt_d.step()
        return loss.item() + bl.item()

    return step


# ------------------------------------------------------------------- gvfrl step
def make_ours(light, fuse_next, channels_last=True, autocast_dtype=None):
    pred = make_gvf_predictor(H, W, 8, light=light, channels_last=channels_last)
    disc = make_behavior_discriminator(H, W, light=light, channels_last=channels_last)
    gl = GVFLoss(pred, gammas=GAMMAS, correction="resampling", rho_bar=1.0, fuse_next=fuse_next,
                 autocast_dtype=autocast_dtype)
    bl = BehaviorLoss(disc, UniformBox.jackal(), autocast_dtype=autocast_dtype)
    opt_g = torch.optim.Adam(gl.parameters(), lr=1e-4, fused=True)
    opt_d = torch.optim.Adam(bl.parameters(), lr=1e-4, fused=True)

    def step(td, ub):
        out = gl(td)
        opt_g.zero_grad(set_to_none=True)
        out["loss_gvf"].backward()
        opt_g.step()
        bout = bl(ub)
        opt_d.zero_grad(set_to_none=True)
        bout["loss_behavior"].backward()
        opt_d.step()
        return out["loss_gvf"].item() + bout["loss_behavior"].item()

    return step


def fake_batch(seed):
    g = torch.Generator().manual_seed(seed)

    def obs():
        return {"pixels": torch.randint(0, 256, (BATCH, 1, H, W), dtype=torch.uint8, generator=g),
                "speed": torch.rand(BATCH, 1, generator=g), "last_action": torch.rand(BATCH, 2, generator=g)}

    return TensorDict({**obs(), "action": torch.rand(BATCH, 2, generator=g), "rho": torch.ones(BATCH),
                       "rho_bar": torch.ones(BATCH),
                       "next": {**obs(), "cumulant": torch.rand(BATCH, 2, generator=g),
                                "terminated": torch.zeros(BATCH, 1, dtype=torch.bool)}}, [BATCH])


def alternated_rates(steps, seconds, min_rounds=5):
    """Steps per second of each stepper, from its fastest step over alternated rounds.

    The steppers run in turn (A, B, A, B, ...) so that a shared, noisy CPU loads them alike;
    like ``timeit``, the fastest repetition is kept (other load only ever adds time).
    """
    batches = [(fake_batch(i), fake_batch(100 + i).exclude("next")) for i in range(2)]
    for step in steps:  # warm-up (oneDNN primitive creation, allocator)
        step(*batches[0])
        step(*batches[1])
    times = [[] for _ in steps]
    t0, rounds = time.perf_counter(), 0
    while rounds < min_rounds or time.perf_counter() - t0 < seconds:
        for k, step in enumerate(steps):
            t = time.perf_counter()
            step(*batches[rounds % 2])
            times[k].append(time.perf_counter() - t)
        rounds += 1
    return [1.0 / min(ts) for ts in times]


def bench_updates(seconds):
    for label, channels, light in (("paper", PAPER_CHANNELS, False), ("light", LIGHT_CHANNELS, True)):
        torch.manual_seed(0)
        steppers = [make_baseline(channels), make_ours(light, fuse_next=False),
                    make_ours(light, fuse_next=False, channels_last=False),
                    make_ours(light, fuse_next=False, autocast_dtype=torch.bfloat16)]
        if light:  # one forward over s and s' (GVFLoss(fuse_next=True)), for the record
            steppers.append(make_ours(light, fuse_next=True))
        rates = alternated_rates(steppers, seconds)
        emit(f"gvf_train_steps_per_s_{label}", rates[1], "steps/s", rates[0])
        # precision: bf16 (bfloat16 autocast of the networks; AMX on recent Xeons)
        emit(f"gvf_train_steps_per_s_{label}_bf16", rates[3], "steps/s", rates[0])
        # ablation: gvfrl's update with NCHW (contiguous) convolutions, baseline = channels_last
        emit(f"gvf_train_steps_per_s_{label}_contiguous_vs_channels_last", rates[2], "steps/s", rates[1])
        if light:
            emit(f"gvf_train_steps_per_s_{label}_fuse_next", rates[4], "steps/s", rates[0])


# ------------------------------------------------------------------- sampling
def write_dataset(path: Path, n: int) -> TensorDict:
    from tensordict import MemoryMappedTensor

    pix = MemoryMappedTensor.empty((n, 1, H, W), dtype=torch.uint8, filename=str(path / "pixels.memmap"))
    g = torch.Generator().manual_seed(0)
    block = torch.randint(0, 256, (10_000, 1, H, W), dtype=torch.uint8, generator=g)
    for s in range(0, n, 10_000):
        e = min(n, s + 10_000)
        pix[s:e] = block[: e - s].roll(s // 10_000, dims=-1)
    done = torch.zeros(n, dtype=torch.bool)
    done[torch.arange(n) % 20_000 == 19_999] = True
    done[-1] = True
    small = TensorDict(
        {"alpha": torch.rand(n) * 2 - 1, "beta": torch.rand(n) - 0.5, "speed": torch.rand(n) * 0.5,
         "action": torch.rand(n, 2), "last_action": torch.rand(n, 2), "done": done,
         "bag_id": (torch.arange(n) // 20_000).int()},
        [n],
    ).memmap(str(path / "small"))
    small.unlock_()
    small.set("pixels", pix)
    return small


def bench_sampling(rows, seconds):
    tmp = Path(tempfile.mkdtemp(prefix="bench_gvf_", dir="/tmp"))
    try:
        ds = write_dataset(tmp, rows)
        replay = OfflineReplay(ds, rows, flip=True, generator=torch.Generator().manual_seed(0))
        tr = replay.transition_rows()
        vindex = replay.virtual_index(tr, torch.rand(tr.numel()) < 0.5)
        g = torch.Generator().manual_seed(1)
        for chunk, rho in zip(vindex.split(50_000), (torch.rand(vindex.numel(), generator=g) * 5 + 0.01).split(50_000)):
            replay.extend(chunk, rho=rho)
        # touch the pages once (page cache warm, as during training)
        for s in range(0, rows, 50_000):
            ds.get("pixels")[s : s + 50_000].sum()

        def ours():
            replay.sample(BATCH, "rho")

        def naive():
            index, _ = replay.buffer.sampler.sample(replay.buffer.storage, BATCH)
            r = replay.buffer.storage[index]["vindex"] // 2
            a, b = ds[r], ds[r + 1]
            return a["pixels"].sum() + b["pixels"].sum()

        rates = {}
        for name, fn in (("ours", ours), ("naive", naive)):
            fn()
            best = 0.0
            for _ in range(2):
                n, t0 = 0, time.perf_counter()
                while time.perf_counter() - t0 < seconds:
                    fn()
                    n += 1
                best = max(best, n / (time.perf_counter() - t0))
            rates[name] = best
        emit(f"replay_rho_sample_gather_batches_per_s_{rows // 1000}k", rates["ours"], "batches/s", rates["naive"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="shorter timings")
    parser.add_argument("--rows", type=int, default=500_000, help="replay/dataset size for the sampling bench")
    parser.add_argument("--skip-updates", action="store_true")
    parser.add_argument("--skip-sampling", action="store_true")
    parser.add_argument(
        "--threads", type=int, default=1,
        help="torch intra-op threads (default 1: on a shared 2-core machine two OpenMP threads "
             "stall at barriers whenever another process takes a core; 0 = torch's default)",
    )
    args = parser.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    seconds = 4.0 if args.quick else 8.0
    if not args.skip_updates:
        bench_updates(seconds)
    if not args.skip_sampling:
        bench_sampling(args.rows, 1.0 if args.quick else 3.0)



if __name__ == "__main__":
    main()
