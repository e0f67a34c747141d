"""GVFTrainer learns a known answer from images: a moving bar whose GVF has a closed form.

The world: a ring of N_STATES positions, drawn as a bright vertical bar (columns
4 s .. 4 s + 3 of a 12 x 24 image). The steering action moves the bar: x = steer / (pi/2) >
1/3 steps to s + 1, x < -1/3 to s - 1, otherwise it stays (mod N_STATES); the target speed is
ignored. The mirror image of position s is position N - 1 - s, and negating the steering
mirrors the move, so the world is mirror-symmetric as the flip augmentation assumes; the two
cumulants (the dataset's alpha and beta of the next row) are antisymmetric under the mirror,
as the lane centeredness and road angle are.

Behavior mu(a|s): steering density (1 + b(s) x) / pi on [-pi/2, pi/2] (b antisymmetric:
mu is mirror-symmetric), target speed uniform on [0, 1] m/s. Target tau: uniform on the same
box (= the proposal eta), so under tau the bar steps left, stays or steps right with
probability 1/3 each, while mu favours one direction per state (up to 0.51 vs 0.16). The
true GVF values under tau solve v = (1 - gamma) P_tau c + gamma P_tau v exactly.

Learned through the public trainer API only (``GVFTrainer.offline``, ``train``,
``predictor``): rho from the learned discriminator at write time, flip on, rho-proportional
resampling.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from gvfrl.gvf import GVFTrainConfig, GVFTrainer
from gvfrl.gvf.policies import UniformPolicy
from gvfrl.modules.networks import STATE_KEYS, BehaviorNetwork, GVFNetwork, ImageStateEncoder

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("one_torch_thread")]

N_STATES, H, W = 6, 12, 24
GAMMAS = (0.0, 0.5, 0.9)
X0 = 1.0 / 3.0  # |steer| / (pi / 2) below this: the bar stays
B = np.array([0.8, -0.8, 0.8, -0.8, 0.8, -0.8])  # mu's skew per state: b(N - 1 - s) = -b(s)
ALPHA = (np.arange(N_STATES) - 2.5) / 2.5  # antisymmetric cumulants of the state
BETA = np.sin(2 * np.pi * (np.arange(N_STATES) + 0.5) / N_STATES)
ETA_LOW, ETA_HIGH = (-math.pi / 2, 0.0), (math.pi / 2, 1.0)
# Tolerances of the learned values (the cumulants lie in [-1, 1]), on the prediction averaged
# over the last AVERAGE_OVER updates (the rho-weighted TD targets are noisy at a constant
# learning rate): max |error| over states and GVFs, and mean |error| as a fraction of the mean
# distance between the target's and the behavior's values (uncorrected learning would land
# on the latter: 0.28 / 0.26 / 0.12 away at gamma 0 / 0.5 / 0.9).
MAX_ERROR = 0.08
MEAN_ERROR_FRACTION = 0.3
UPDATES, AVERAGE_OVER, EVERY = 1000, 250, 50


def image(s: int) -> np.ndarray:
    img = np.full((1, H, W), 30, np.uint8)
    img[:, :, 4 * s:4 * s + 4] = 220
    return img


def move(x: np.ndarray) -> np.ndarray:
    return np.where(x > X0, 1, np.where(x < -X0, -1, 0))


def transition_matrix(b: np.ndarray) -> np.ndarray:
    """P[s, s'] when steering has density (1 + b(s) x) / 2 in x = steer / (pi / 2):
    P(x > X0) = (1 - X0) / 2 + b (1 - X0^2) / 4, P(x < -X0) = (1 - X0) / 2 - b (1 - X0^2) / 4."""
    P = np.zeros((N_STATES, N_STATES))
    for s in range(N_STATES):
        up = (1 - X0) / 2 + b[s] * (1 - X0 ** 2) / 4
        down = (1 - X0) / 2 - b[s] * (1 - X0 ** 2) / 4
        P[s, (s + 1) % N_STATES] += up
        P[s, (s - 1) % N_STATES] += down
        P[s, s] += 1 - up - down
    return P


def gvf_values(P: np.ndarray) -> np.ndarray:
    """(N_STATES, 2 * len(GAMMAS)) cumulant-major values with cumulant scaling (1 - gamma)."""
    c = np.stack([ALPHA, BETA], 1)
    out = np.zeros((N_STATES, 2, len(GAMMAS)))
    for j, g in enumerate(GAMMAS):
        out[:, :, j] = np.linalg.solve(np.eye(N_STATES) - g * P, (1 - g) * P @ c)
    return out.reshape(N_STATES, -1)


def make_dataset(n_bags: int = 4, bag_len: int = 700, seed: int = 0) -> TensorDict:
    """Random walks of the bar under mu, in the processed-dataset layout."""
    rng = np.random.default_rng(seed)
    states, actions, bags = [], [], []
    for bag in range(n_bags):
        s = int(rng.integers(N_STATES))
        for _ in range(bag_len):
            while True:  # x from (1 + b x) / 2 on [-1, 1] by rejection
                x = rng.uniform(-1, 1)
                if rng.uniform(0, 1 + abs(B[s])) < 1 + B[s] * x:
                    break
            states.append(s)
            actions.append((x * math.pi / 2, rng.uniform(0, 1)))
            bags.append(bag)
            s = int((s + move(np.array(x))) % N_STATES)
    s, a, bag = np.array(states), np.array(actions, np.float32), np.array(bags, np.int32)
    n = len(s)
    first = np.r_[True, bag[1:] != bag[:-1]]
    done = np.r_[bag[1:] != bag[:-1], True]
    last = np.where(first[:, None], a, np.roll(a, 1, 0))
    return TensorDict({
        "pixels": torch.from_numpy(np.stack([image(i) for i in s])),
        "alpha": torch.tensor(ALPHA[s], dtype=torch.float32),
        "beta": torch.tensor(BETA[s], dtype=torch.float32),
        "speed": torch.full((n,), 0.3),
        "action": torch.from_numpy(a),
        "last_action": torch.from_numpy(last),
        "done": torch.from_numpy(done),
        "bag_id": torch.from_numpy(bag),
        "road_id": torch.zeros(n, dtype=torch.int32),
        "stamp": torch.arange(n, dtype=torch.float64) * 0.1,
        "state": torch.from_numpy(s),
    }, [n])


def test_closed_form_of_the_test_world():
    """The reference itself: rows of P sum to 1, tau = eta gives 1/3 per move, the values
    solve the Bellman equation, are antisymmetric under the mirror, and the behavior's
    values (no correction) are far from the target's."""
    P_tau, P_mu = transition_matrix(np.zeros(N_STATES)), transition_matrix(B)
    np.testing.assert_allclose(P_tau.sum(1), 1) and np.testing.assert_allclose(P_mu.sum(1), 1)
    np.testing.assert_allclose(P_tau[0, [5, 0, 1]], 1 / 3)
    v = gvf_values(P_tau).reshape(N_STATES, 2, len(GAMMAS))
    c = np.stack([ALPHA, BETA], 1)
    for j, g in enumerate(GAMMAS):
        np.testing.assert_allclose(v[:, :, j], P_tau @ ((1 - g) * c + g * v[:, :, j]), atol=1e-12)
    mirror = N_STATES - 1 - np.arange(N_STATES)
    np.testing.assert_allclose(v[mirror], -v, atol=1e-12)
    assert np.abs(gvf_values(P_mu) - gvf_values(P_tau)).max() > 0.1
    # the simulated walk follows P_mu
    ds = make_dataset(n_bags=1, bag_len=6000, seed=1)
    s = ds["state"].numpy()
    counts = np.zeros((N_STATES, N_STATES))
    np.add.at(counts, (s[:-1], s[1:]), 1)
    np.testing.assert_allclose(counts / counts.sum(1, keepdims=True), P_mu, atol=0.05)


def _predict(trainer, ds, mirrored: bool = False) -> np.ndarray:
    """Mean prediction per state over the dataset rows of that state (optionally on the
    mirrored rows: image flipped left-right, last steering negated)."""
    pixels, last = ds["pixels"].clone(), ds["last_action"].clone()
    if mirrored:
        pixels, last[:, 0] = pixels.flip(-1), -last[:, 0]
    td = TensorDict({"pixels": pixels, "speed": ds["speed"].unsqueeze(-1), "last_action": last}, ds.shape)
    pred = trainer.predictor
    was = pred.training
    pred.eval()
    with torch.no_grad():
        phi = pred(td)["phi"].double().numpy()
    pred.train(was)
    s = ds["state"].numpy()
    return np.stack([phi[s == i].mean(0) for i in range(N_STATES)])


def _small_networks():
    """The project's GVF and discriminator networks, sized for 12 x 24 images (two stride-2
    convolutions, one hidden layer of 64): the paper-sized heads would only slow the test."""
    encoder = lambda: ImageStateEncoder(H, W, channels=(8, 16), kernels=(3, 3))  # noqa: E731
    predictor = TensorDictModule(GVFNetwork(encoder(), 2 * len(GAMMAS), hidden=(64,)),
                                 in_keys=list(STATE_KEYS), out_keys=["phi"])
    discriminator = TensorDictModule(BehaviorNetwork(encoder(), 2, hidden=(64,)),
                                     in_keys=[*STATE_KEYS, "action"], out_keys=["behavior_logit"])
    return predictor, discriminator


def test_trainer_learns_the_target_policy_values_from_images():
    ds = make_dataset()
    cfg = GVFTrainConfig(
        capacity=1500, warmup=600, batch_size=128, total_updates=UPDATES, gammas=GAMMAS,
        eta_low=ETA_LOW, eta_high=ETA_HIGH, flip=True, correction="resampling",
        push_per_update=4, push_chunk=64, refresh_every=100, light=True, image_hw=(H, W),
        lr_gvf=3e-3, lr_behavior=1e-2, seed=0, log_every=10_000, checkpoint_every=0)
    torch.manual_seed(0)
    predictor, discriminator = _small_networks()
    trainer = GVFTrainer.offline(cfg, ds.exclude("state"), predictor=predictor,
                                 discriminator=discriminator,
                                 target_policy=UniformPolicy(ETA_LOW, ETA_HIGH))
    trainer.train(UPDATES - AVERAGE_OVER)
    plain, mirrored = [], []
    while trainer.step < UPDATES:
        trainer.train(EVERY)
        plain.append(_predict(trainer, ds))
        mirrored.append(_predict(trainer, ds, mirrored=True))
    pred, pred_mirrored = np.mean(plain, 0), np.mean(mirrored, 0)
    true = gvf_values(transition_matrix(np.zeros(N_STATES)))
    behavior = gvf_values(transition_matrix(B))
    err = np.abs(pred - true)
    assert err.max() <= MAX_ERROR, (err.max(), pred.round(3), true.round(3))
    assert err.mean() <= MEAN_ERROR_FRACTION * np.abs(behavior - true).mean(), err.mean()
    # closer to the target's values than to the behavior's, in every state
    assert (np.abs(pred - true).sum(1) < np.abs(pred - behavior).sum(1)).all()
    # phi(mirrored image) = the mirrored prediction: both cumulants change sign (the true
    # values are exact mirrors, each prediction is within MAX_ERROR of its own)
    assert np.abs(pred_mirrored + pred).max() <= 2 * MAX_ERROR
