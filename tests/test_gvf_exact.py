"""A small tabular MDP with known behavior and target policies, for exact-answer GVF tests.

Ring of N states, three actions (step left, stay, step right), deterministic moves; one-hot
state features; two cumulants of the next state. The true GVF values under tau solve the
Bellman equations v = sc * P_tau c + gamma * P_tau v (sc = 1 - gamma with cumulant scaling).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

N_STATES = 6
N_ACTIONS = 3
GAMMAS = (0.0, 0.5, 0.9)


def _policy(rows) -> np.ndarray:
    p = np.asarray(rows, dtype=np.float64)
    return p / p.sum(1, keepdims=True)


# behavior mu: favours stepping right; target tau: favours staying / stepping left.
MU = _policy([[0.2, 0.3, 0.5], [0.3, 0.3, 0.4], [0.15, 0.35, 0.5], [0.25, 0.25, 0.5], [0.2, 0.4, 0.4], [0.3, 0.2, 0.5]])
TAU = _policy([[0.6, 0.3, 0.1], [0.5, 0.4, 0.1], [0.2, 0.7, 0.1], [0.4, 0.2, 0.4], [0.1, 0.8, 0.1], [0.7, 0.2, 0.1]])


def next_state(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    return (s + a - 1) % N_STATES


def cumulants(s_next: np.ndarray) -> np.ndarray:
    """(.., 2): c1 = 1 + s'/N, c2 = 2 + cos(2 pi s' / N)."""
    s_next = np.asarray(s_next, dtype=np.float64)
    return np.stack([1.0 + s_next / N_STATES, 2.0 + np.cos(2 * np.pi * s_next / N_STATES)], -1)


def true_values(gammas=GAMMAS, scale_cumulant: bool = True) -> np.ndarray:
    """(N_STATES, 2 * len(gammas)) cumulant-major true GVF values under TAU."""
    P = np.zeros((N_STATES, N_STATES))
    for s in range(N_STATES):
        for a in range(N_ACTIONS):
            P[s, next_state(np.array(s), np.array(a))] += TAU[s, a]
    c = cumulants(np.arange(N_STATES))
    out = np.zeros((N_STATES, 2, len(gammas)))
    for j, g in enumerate(gammas):
        sc = (1 - g) if scale_cumulant else 1.0
        v = np.linalg.solve(np.eye(N_STATES) - g * P, sc * P @ c)
        out[:, :, j] = v
    return out.reshape(N_STATES, -1)


def make_data(n: int, seed: int = 0) -> TensorDict:
    """n transitions: s uniform, a ~ MU(s); one-hot observations and actions, true rho."""
    rng = np.random.default_rng(seed)
    s = rng.integers(0, N_STATES, n)
    u = rng.random(n)
    a = (u[:, None] > np.cumsum(MU[s], 1)).sum(1)
    s1 = next_state(s, a)
    eye_s, eye_a = torch.eye(N_STATES), torch.eye(N_ACTIONS)
    return TensorDict(
        {
            "observation": eye_s[s],
            "action": eye_a[a],
            "state": torch.as_tensor(s),
            "true_rho": torch.as_tensor(TAU[s, a] / MU[s, a], dtype=torch.float32),
            "next": {
                "observation": eye_s[s1],
                "cumulant": torch.as_tensor(cumulants(s1), dtype=torch.float32),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        batch_size=[n],
    )


class TabularPolicy:
    """pi(a|s) from a table, on one-hot observation/action."""

    def __init__(self, table: np.ndarray) -> None:
        self.log_table = torch.as_tensor(np.log(table), dtype=torch.float32)

    def log_prob(self, action, tensordict):
        s = tensordict.get("observation").argmax(-1)
        return self.log_table[s, action.argmax(-1)]


class UniformCategorical:
    """eta: uniform over the three one-hot actions."""

    def sample(self, shape):
        return torch.eye(N_ACTIONS)[torch.randint(N_ACTIONS, tuple(shape))]

    def log_prob(self, action, tensordict=None):
        return torch.full(action.shape[:-1], -float(np.log(N_ACTIONS)))


class OuterLogit(nn.Module):
    """Tabular discriminator logit W[s, a] (linear on the outer product of one-hots)."""

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(N_STATES * N_ACTIONS, 1)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, observation, action):
        return self.linear((observation[..., :, None] * action[..., None, :]).flatten(-2))


def make_predictor(n_phi: int = 2 * len(GAMMAS)) -> TensorDictModule:
    lin = nn.Linear(N_STATES, n_phi, bias=False)
    nn.init.zeros_(lin.weight)
    return TensorDictModule(lin, in_keys=["observation"], out_keys=["phi"])


def make_discriminator() -> TensorDictModule:
    return TensorDictModule(OuterLogit(), in_keys=["observation", "action"], out_keys=["behavior_logit"])


def predictions(predictor: TensorDictModule) -> np.ndarray:
    with torch.no_grad():
        td = predictor(TensorDict({"observation": torch.eye(N_STATES)}, [N_STATES]))
    return td["phi"].double().numpy()


# ---------------------------------------------------------------------------- tests
import pytest  # noqa: E402

from gvfrl.data import ImportanceRatio, TransitionReplay  # noqa: E402
from gvfrl.objectives import BehaviorLoss, GVFLoss  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

N_DATA = 12_000



def _train_gvf(replay: TransitionReplay, correction: str, n_updates: int = 700, batch: int = 256, seed: int = 0):
    torch.manual_seed(seed)
    predictor = make_predictor()
    loss = GVFLoss(predictor, gammas=GAMMAS, correction=correction)
    optim = torch.optim.Adam(loss.parameters(), lr=0.05)
    sched = torch.optim.lr_scheduler.LambdaLR(optim, lambda k: max(0.02, 1.0 - k / n_updates))
    mode = "rho" if correction == "resampling" else "uniform"
    for _ in range(n_updates):
        if correction == "resampling":
            loss.rho_bar = replay.rho_bar
        out = loss(replay.sample(batch, mode))
        optim.zero_grad()
        out["loss_gvf"].backward()
        optim.step()
        sched.step()
    return predictions(predictor)


def _max_rel_err(pred: np.ndarray, true: np.ndarray) -> float:
    return float(np.max(np.abs(pred - true) / np.abs(true)))


@pytest.fixture(scope="module")
def data():
    return make_data(N_DATA, seed=0)


@pytest.mark.parametrize("correction", ["resampling", "weighting"])
def test_known_mu_converges_to_bellman_solution(data, correction):
    replay = TransitionReplay(N_DATA, generator=torch.Generator().manual_seed(1))
    replay.extend(data.clone().set("rho", data["true_rho"]))
    pred = _train_gvf(replay, correction)
    assert _max_rel_err(pred, true_values()) <= 0.05


def test_no_correction_is_biased(data):
    """Sanity of the test itself: ignoring rho learns mu's values, far from tau's."""
    replay = TransitionReplay(N_DATA, generator=torch.Generator().manual_seed(1))
    replay.extend(data.clone().set("rho", data["true_rho"]))
    pred = _train_gvf(replay, "none", n_updates=400)
    assert _max_rel_err(pred, true_values()) > 0.10


def test_learned_discriminator_ratio_and_values(data):
    torch.manual_seed(0)
    disc = make_discriminator()
    eta = UniformCategorical()
    bloss = BehaviorLoss(disc, eta)
    optim = torch.optim.Adam(bloss.parameters(), lr=0.05)
    gen = torch.Generator().manual_seed(2)
    for _ in range(800):
        batch = data[torch.randint(N_DATA, (256,), generator=gen)]
        out = bloss(batch)
        optim.zero_grad()
        out["loss_behavior"].backward()
        optim.step()
    # g -> mu / (mu + eta) in every cell
    ir = ImportanceRatio(disc, TabularPolicy(TAU), eta)
    replay = TransitionReplay(N_DATA, importance=ir, generator=torch.Generator().manual_seed(1))
    replay.extend(data.exclude("true_rho"))
    rho = replay.buffer.storage[:N_DATA]["rho"]
    corr = np.corrcoef(rho.numpy(), data["true_rho"].numpy())[0, 1]
    assert corr >= 0.9
    pred = _train_gvf(replay, "resampling")
    assert _max_rel_err(pred, true_values()) <= 0.10


def test_true_values_solve_bellman():
    """The reference solution itself: v = sc * P c + gamma * P v, checked by Monte Carlo-free identity."""
    v = true_values().reshape(N_STATES, 2, len(GAMMAS))
    c = cumulants(np.arange(N_STATES))
    for s in range(N_STATES):
        for j, g in enumerate(GAMMAS):
            rhs = sum(
                TAU[s, a] * ((1 - g) * c[next_state(np.array(s), np.array(a))] + g * v[next_state(np.array(s), np.array(a)), :, j])
                for a in range(N_ACTIONS)
            )
            np.testing.assert_allclose(v[s, :, j], rhs, rtol=1e-12)
