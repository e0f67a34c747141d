"""Behavioral check of BCQ: on noisy offline Pendulum-v1 data, BCQ beats behavior cloning.

The behavior policy is a good energy-based swing-up + PD balance controller (about -160 return)
that acts only 30% of the time; otherwise it applies a uniform random torque in [-2, 2]. Behavior
cloning (MSE regression) learns the conditional mean, ~0.3 x the good torque, which cannot swing
the pendulum up (about -860). BCQ's VAE covers the good action and its critic picks it, so BCQ
returns far more, and its trained perturbation raises Q1 over the decoded actions (the actor's
objective, which the returns alone do not check). About 20 s on 2 cores (one torch thread: the
networks are small).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.objectives import SoftUpdate

from gvfrl.agents import BCQPolicy, make_bcq_networks
from gvfrl.objectives import BCQLoss

GOOD_FRACTION = 0.3
EPISODES, STEPS = 30, 200
UPDATES, BATCH = 3000, 128

pytestmark = pytest.mark.filterwarnings("error")


def swing_up_controller(obs: np.ndarray) -> float:
    """Energy pumping far from the top (dE/dt = u * omega), PD near the top; torque in [-2, 2]."""
    c, s, w = obs
    if c > 0.85:
        u = -(12.0 * np.arctan2(s, c) + 2.5 * w)
    else:
        energy = w**2 / 6.0 + 5.0 * c  # (1/2) I w^2 + m g (l/2) cos(theta), I = 1/3, upright = 5
        u = 3.0 * (5.0 - energy) * np.sign(w if abs(w) > 1e-3 else 1.0)
    return float(np.clip(u, -2.0, 2.0))


def collect(env, rng) -> TensorDict:
    obs_l, act_l, rew_l, nxt_l = [], [], [], []
    for ep in range(EPISODES):
        obs, _ = env.reset(seed=ep)
        for _ in range(STEPS):
            a = swing_up_controller(obs) if rng.random() < GOOD_FRACTION else rng.uniform(-2.0, 2.0)
            nxt, r, _, _, _ = env.step(np.array([a], dtype=np.float32))
            obs_l.append(obs), act_l.append([a]), rew_l.append([r]), nxt_l.append(nxt)
            obs = nxt
    t = lambda x: torch.tensor(np.array(x), dtype=torch.float32)  # noqa: E731
    n = len(obs_l)
    return TensorDict(
        {
            "psi": t(obs_l),
            "action": t(act_l),
            "next": {
                "psi": t(nxt_l),
                "reward": t(rew_l) / 10.0,  # scale only; the argmax is unchanged
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),  # Pendulum only truncates
            },
        },
        [n],
    )


def average_return(env, act, episodes=5, seed=1000) -> float:
    total = []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        ret = 0.0
        for _ in range(STEPS):
            obs, r, _, _, _ = env.step(np.array([act(obs)], dtype=np.float32))
            ret += r
        total.append(ret)
    return float(np.mean(total))


def perturbation_gain(nets, states: torch.Tensor, samples: int = 10, seed: int = 0) -> torch.Tensor:
    """Per decoded action: Q1(s, xi(s, D(s, z))) - Q1(s, D(s, z)), z from the clipped prior."""
    g = torch.Generator().manual_seed(seed)
    rep = states.repeat_interleave(samples, 0)
    with torch.no_grad():
        decoded = nets.vae.decode(rep, nets.vae.sample_prior((rep.shape[0],), generator=g))
        return (nets.qvalue.q1(rep, nets.actor(rep, decoded)) - nets.qvalue.q1(rep, decoded)).squeeze(-1)


def test_bcq_beats_behavior_cloning_on_noisy_pendulum_data():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = gym.make("Pendulum-v1")
        data = collect(env, np.random.default_rng(0))
        n = data.shape[0]
        g = torch.Generator().manual_seed(0)

        torch.manual_seed(0)
        nets = make_bcq_networks(3, [-2.0], [2.0], hidden=64, latent_dim=2)
        loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, num_action_samples=10)
        loss.make_value_estimator(gamma=0.97)
        updater = SoftUpdate(loss, tau=0.005)
        opt = torch.optim.Adam(loss.parameters(), lr=1e-3, foreach=True)  # multi-tensor Adam: the same returns, ~10% faster
        for _ in range(UPDATES):
            out = loss(data[torch.randint(0, n, (BATCH,), generator=g)])
            opt.zero_grad()
            (out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]).backward()
            opt.step()
            updater.step()

        bc = nn.Sequential(nn.Linear(3, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, 1))
        bc_opt = torch.optim.Adam(bc.parameters(), lr=1e-3, foreach=True)
        for _ in range(UPDATES):
            batch = data[torch.randint(0, n, (BATCH,), generator=g)]
            bc_loss = (2.0 * torch.tanh(bc(batch["psi"])) - batch["action"]).pow(2).mean()
            bc_opt.zero_grad()
            bc_loss.backward()
            bc_opt.step()

        policy = BCQPolicy(nets.actor, nets.qvalue, nets.vae, num_samples=10)
        with torch.no_grad():
            to_t = lambda o: torch.as_tensor(o, dtype=torch.float32)  # noqa: E731
            bcq_return = average_return(env, lambda o: float(policy.select_action(to_t(o)[None])[0, 0]))
            bc_return = average_return(env, lambda o: float(2.0 * torch.tanh(bc(to_t(o)))[0]))
        behavior_return = float(data["next", "reward"].sum()) * 10.0 / EPISODES
        gain = perturbation_gain(nets, data["psi"])
        env.close()
    finally:
        torch.set_num_threads(threads)
    # measured: BCQ about -200 to -300, BC about -900, behavior about -760, good controller -160
    assert bcq_return > bc_return + 300.0, (bcq_return, bc_return)
    assert bcq_return > behavior_return + 200.0, (bcq_return, behavior_return)
    # the trained perturbation xi raises Q1 over the VAE's decoded actions (its objective);
    # measured: mean gain +0.0099 (Q of reward / 10), positive for 86% of the decoded actions;
    # with the actor loss's sign flipped -0.011 and 12% (while both return checks above still pass)
    assert float(gain.mean()) > 0.0, float(gain.mean())
    assert float((gain > 0).float().mean()) > 0.7, float((gain > 0).float().mean())
