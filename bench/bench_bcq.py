"""Benchmark: BCQ updates per second, gvfrl's BCQLoss against an eager reference-style BCQ.

Figures (one JSON line each):
- ``bcq_updates_per_s_psi``: GVF-BCQ, 11-dim psi state, 2-dim action, batch 128, hidden 256,
  latent 4, 10 action samples, float32.
- ``bcq_updates_per_s_psi_bf16_target``: ours with ``BCQLoss(autocast_dtype=torch.bfloat16)``
  (the no-grad critic target under bfloat16 autocast, AMX on this CPU); ``ratio`` is against the
  float32 baseline, ``ratio_same_precision`` against the baseline with its target under the
  same autocast.
- ``bcq_updates_per_s_e2e_image``: E2E-BCQ on 1x60x120 uint8 images (+ speed, last action),
  same sizes, the project's Fig. 10 extractor ``gvfrl.modules.ImageStateEncoder`` (paper-sized:
  4 stride-2 convs 32-64-64-128, 4099 features) on both sides.

- ``bcq_updates_per_s_*_vs_d3rlpy``: the same figures against d3rlpy 2.8.1's BCQ configured
  the same (``bench/d3rlpy_bcq.py``), run right after ours in its own environment
  ``.venv-d3rlpy`` (``make bench-d3rlpy``; d3rlpy pins ``gymnasium==1.0.0``, so it cannot share
  the project's). Skipped, with a note, when that environment is missing.

In-process baseline (``baseline_kind`` in the JSON): a straightforward eager
PyTorch BCQ update mirroring the reference code (sfujim/BCQ) and d3rlpy's structure: separate
actor, critic and VAE networks with their own optimizers (plain ``torch.optim.Adam``), separate
forwards and backwards per term, the state repeated before the networks in the target (so with
images every network runs its own CNN on the 10x repeated batch, as d3rlpy's BCQ does), and a
per-parameter Python loop for the soft target update. d3rlpy's per-transition Python replay
sampling is left out. Both sides use the same batch, sizes and torch threads (``--threads``,
default 1 as bench_gvf: with 2 threads on the shared, busy 2-core machine both sides slowed
down ~7-25x and the figures were noise).

Run: ``python bench/bench_bcq.py [--quick]``; about a minute on an idle 2-core CPU (the image
baseline alone takes a few seconds per update).
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import subprocess
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from gvfrl.agents import make_bcq_networks
from gvfrl.modules import ImageStateEncoder
from gvfrl.objectives import BCQLoss, FusedSoftUpdate

LOW = torch.tensor([-math.pi / 2, 0.1])
HIGH = torch.tensor([math.pi / 2, 0.6])
BATCH, HIDDEN, LATENT, SAMPLES = 128, 256, 4, 10
IMG = (1, 60, 120)


# ---------------------------------------------------------------- shared pieces
def make_encoder() -> nn.Module:
    """The project's Fig. 10 extractor (gvfrl.modules.ImageStateEncoder, paper-sized, 60x120)."""
    return ImageStateEncoder(IMG[1], IMG[2])


def make_batch(image: bool, batch: int = BATCH) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    act = LOW + (HIGH - LOW) * torch.rand(batch, 2, generator=g)

    def obs():
        if image:
            return {
                "pixels": torch.randint(0, 256, (batch, *IMG), dtype=torch.uint8, generator=g),
                "speed": torch.rand(batch, 1, generator=g),
                "last_action": LOW + (HIGH - LOW) * torch.rand(batch, 2, generator=g),
            }
        return {"psi": torch.randn(batch, 11, generator=g)}

    nxt = obs()
    nxt.update(
        reward=torch.randn(batch, 1, generator=g),
        done=torch.zeros(batch, 1, dtype=torch.bool),
        terminated=torch.zeros(batch, 1, dtype=torch.bool),
    )
    return TensorDict({**obs(), "action": act, "next": nxt}, [batch])


# ---------------------------------------------------------------- gvfrl side
def make_ours(image: bool, autocast: bool = False):
    extractor = None
    state_dim = 11
    if image:
        enc = make_encoder()
        state_dim = enc.out_features
        extractor = TensorDictModule(enc, in_keys=["pixels", "speed", "last_action"], out_keys=["psi"])
    nets = make_bcq_networks(state_dim, LOW, HIGH, hidden=HIDDEN, latent_dim=LATENT)
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, bounds=(LOW, HIGH), feature_extractor=extractor,
                   num_action_samples=SAMPLES, autocast_dtype=torch.bfloat16 if autocast else None)
    loss.make_value_estimator(gamma=0.99)
    updater = FusedSoftUpdate(loss, tau=0.005)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-4, fused=True)

    def step(td):
        out = loss(td)
        total = out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
        updater.step()

    return step


# ---------------------------------------------------------------- eager baseline
def _head(in_dim, out_dim):
    return nn.Sequential(nn.Linear(in_dim, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                         nn.Linear(HIDDEN, out_dim))


class _Obs(nn.Module):
    """Each baseline network owns its encoder (identity for psi), as in d3rlpy."""

    def __init__(self, image: bool):
        super().__init__()
        self.enc = make_encoder() if image else None
        self.out_dim = self.enc.out_features if image else 11

    def forward(self, obs):
        return obs if self.enc is None else self.enc(*obs)


class RefActor(nn.Module):
    def __init__(self, image):
        super().__init__()
        self.obs = _Obs(image)
        self.net = _head(self.obs.out_dim + 2, 2)

    def forward(self, obs, a):
        d = 0.05 * (HIGH - LOW) / 2 * torch.tanh(self.net(torch.cat([self.obs(obs), a], 1)))
        return torch.max(torch.min(a + d, HIGH), LOW)


class RefCritic(nn.Module):
    def __init__(self, image):
        super().__init__()
        self.obs1, self.obs2 = _Obs(image), _Obs(image)
        self.q1 = _head(self.obs1.out_dim + 2, 1)
        self.q2 = _head(self.obs2.out_dim + 2, 1)

    def forward(self, obs, a):
        return self.q1(torch.cat([self.obs1(obs), a], 1)), self.q2(torch.cat([self.obs2(obs), a], 1))

    def first(self, obs, a):
        return self.q1(torch.cat([self.obs1(obs), a], 1))


class RefVAE(nn.Module):
    def __init__(self, image):
        super().__init__()
        self.obs_e, self.obs_d = _Obs(image), _Obs(image)
        self.e = _head(self.obs_e.out_dim + 2, 2 * LATENT)
        self.d = _head(self.obs_d.out_dim + LATENT, 2)

    def forward(self, obs, a):
        mean, log_std = self.e(torch.cat([self.obs_e(obs), a], 1)).chunk(2, 1)
        std = log_std.clamp(-4, 15).exp()
        z = mean + std * torch.randn_like(std)
        return self.decode(obs, z), mean, std

    def decode(self, obs, z=None):
        s = self.obs_d(obs)
        if z is None:
            z = torch.randn(s.shape[0], LATENT).clamp(-0.5, 0.5)
        return (HIGH + LOW) / 2 + (HIGH - LOW) / 2 * torch.tanh(self.d(torch.cat([s, z], 1)))


def make_baseline(image: bool, autocast: bool = False):
    """Reference-style eager BCQ step; ``autocast``: its no-grad target under bfloat16 autocast."""
    actor, critic, vae = RefActor(image), RefCritic(image), RefVAE(image)
    actor_t, critic_t = copy.deepcopy(actor), copy.deepcopy(critic)
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-4)
    opt_c = torch.optim.Adam(critic.parameters(), lr=1e-4)
    opt_v = torch.optim.Adam(vae.parameters(), lr=1e-4)
    keys = ("pixels", "speed", "last_action") if image else ("psi",)

    def get(td):
        vals = tuple(td[k] for k in keys)
        return vals if image else vals[0]

    def rep(obs):
        if image:
            return tuple(torch.repeat_interleave(o, SAMPLES, 0) for o in obs)
        return torch.repeat_interleave(obs, SAMPLES, 0)

    def step(td):
        s, a, s2 = get(td), td["action"], get(td["next"])
        r, not_done = td["next", "reward"], (~td["next", "terminated"]).float()
        recon, mean, std = vae(s, a)
        recon, mean, std = recon.float(), mean.float(), std.float()
        vae_loss = F.mse_loss(recon, a) + 0.5 * (-0.5 * (1 + torch.log(std.pow(2)) - mean.pow(2) - std.pow(2)).mean())
        opt_v.zero_grad()
        vae_loss.backward()
        opt_v.step()
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            s2r = rep(s2)
            q1, q2 = critic_t(s2r, actor_t(s2r, vae.decode(s2r)))
            q1, q2 = q1.float(), q2.float()
            q = 0.75 * torch.min(q1, q2) + 0.25 * torch.max(q1, q2)
            q = q.reshape(BATCH, -1).max(1)[0].reshape(-1, 1)
            y = r + not_done * 0.99 * q
        c1, c2 = critic(s, a)
        critic_loss = F.mse_loss(c1.float(), y) + F.mse_loss(c2.float(), y)
        opt_c.zero_grad()
        critic_loss.backward()
        opt_c.step()
        actor_loss = -critic.first(s, actor(s, vae.decode(s))).float().mean()
        opt_a.zero_grad()
        actor_loss.backward()
        opt_a.step()
        for net, tgt in ((critic, critic_t), (actor, actor_t)):
            for p, tp in zip(net.parameters(), tgt.parameters()):
                tp.data.copy_(0.005 * p.data + 0.995 * tp.data)

    return step


# ---------------------------------------------------------------- timing
def rate(step, td, seconds: float, warmup: int, min_updates: int = 3) -> float:
    for _ in range(warmup):
        step(td)
    n, t0 = 0, time.perf_counter()
    while True:
        step(td)
        n += 1
        dt = time.perf_counter() - t0
        if dt >= seconds and n >= min_updates:
            return n / dt


def measure(image: bool, seconds: float, rounds: int, autocast: bool = False) -> dict[str, float]:
    """Best-round updates/s of ours and of the baseline(s), interleaved so all see the same load."""
    torch.manual_seed(0)
    td = make_batch(image)
    sides = {"ours": make_ours(image, autocast), "baseline": make_baseline(image)}
    if autocast:
        sides["baseline_same_precision"] = make_baseline(image, autocast=True)
    warm, least = (1, 2) if image else (5, 3)
    rates: dict[str, list[float]] = {k: [] for k in sides}
    for _ in range(rounds):
        for name, step in sides.items():
            rates[name].append(rate(step, td, seconds, warm, least))
    return {k: max(v) for k, v in rates.items()}


BASELINE_KIND = (
    "eager PyTorch reference-style BCQ (separate networks/optimizers/backwards, state repeated "
    "before the networks, per-network encoders as d3rlpy)"
)
D3RLPY_PYTHON = Path(__file__).resolve().parents[1] / ".venv-d3rlpy" / "bin" / "python"


def d3rlpy_rates(python: Path, threads: int, quick: bool) -> dict[str, dict]:
    """Figures of bench/d3rlpy_bcq.py run with ``python`` (d3rlpy's environment)."""
    cmd = [str(python), str(Path(__file__).with_name("d3rlpy_bcq.py")), "--threads", str(threads)]
    if quick:
        cmd.append("--quick")
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    lines = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
    return {x["name"].removeprefix("d3rlpy_bcq_updates_per_s_"): x for x in lines}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter timing windows")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (default 1: on the shared 2-core machine 2 threads oversubscribe)")
    parser.add_argument("--d3rlpy-python", default=str(D3RLPY_PYTHON),
                        help="python of the environment with d3rlpy (make bench-d3rlpy)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    secs = 1.5 if args.quick else 4.0
    figures = (  # name, image, autocast, timing window (s), rounds
        ("bcq_updates_per_s_psi", False, False, secs, 3),
        ("bcq_updates_per_s_psi_bf16_target", False, True, secs, 2),
        ("bcq_updates_per_s_e2e_image", True, False, secs, 1),
    )
    ours = {}
    for name, image, autocast, window, rounds in figures:
        r = measure(image, window, rounds, autocast)
        ours[name] = r["ours"]
        line = {
            "name": name, "value": round(r["ours"], 2), "unit": "updates/s", "baseline": round(r["baseline"], 2),
            "ratio": round(r["ours"] / r["baseline"], 2), "baseline_kind": BASELINE_KIND,
            "precision": "ours: bfloat16 autocast target; baseline: float32" if autocast else "float32",
        }
        if autocast:
            line["baseline_same_precision"] = round(r["baseline_same_precision"], 2)
            line["ratio_same_precision"] = round(r["ours"] / r["baseline_same_precision"], 2)
        line["config"] = {"batch": BATCH, "hidden": HIDDEN, "latent": LATENT, "action_samples": SAMPLES,
                          "obs": "1x60x120 uint8 + speed + last_action, ImageStateEncoder" if image else "psi 11",
                          "threads": args.threads}
        print(json.dumps(line), flush=True)
    python = Path(args.d3rlpy_python)
    if not python.exists():
        print(json.dumps({"name": "bcq_vs_d3rlpy", "skipped": f"{python} missing: run make bench-d3rlpy"}))
        return
    d3 = d3rlpy_rates(python, args.threads, args.quick)
    for name, key in (("bcq_updates_per_s_psi", "psi"), ("bcq_updates_per_s_psi_bf16_target", "psi"),
                      ("bcq_updates_per_s_e2e_image", "e2e_image")):
        base = d3[key]["value"]
        print(json.dumps({"name": f"{name}_vs_d3rlpy", "value": round(ours[name], 2), "unit": "updates/s",
                          "baseline": base, "ratio": round(ours[name] / base, 2),
                          "baseline_kind": f"d3rlpy {d3[key]['d3rlpy']} BCQ (bench/d3rlpy_bcq.py), float32",
                          "threads": args.threads}), flush=True)


if __name__ == "__main__":
    main()
