"""ImportanceRatio: the formula, clipping, rho-proportional sampling, train-mode safety."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from gvfrl.data import ImportanceRatio, TransitionReplay, buffer_rho_bar, rho_ess
from gvfrl.gvf.policies import LastActionGaussian, UniformBox
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer

pytestmark = pytest.mark.usefixtures("one_torch_thread")



class KnownLogit(nn.Module):
    """logit = 2 * steer - 3 * speed + 0.5 * last_steer, with a dropout layer (mode-sensitive)."""

    def __init__(self) -> None:
        super().__init__()
        self.dropout = nn.Dropout(0.9)
        self.bias = nn.Parameter(torch.zeros(()))

    def forward(self, last_action, action):
        x = 2.0 * action[..., :1] - 3.0 * action[..., 1:] + 0.5 * last_action[..., :1] + self.bias
        return self.dropout(x)


def discriminator():
    return TensorDictModule(KnownLogit(), in_keys=["last_action", "action"], out_keys=["behavior_logit"])


def transitions(n=50, seed=0):
    g = torch.Generator().manual_seed(seed)
    action = torch.stack([(torch.rand(n, generator=g) - 0.5) * 3.0, torch.rand(n, generator=g)], -1)
    last = action + 0.1 * torch.randn(n, 2, generator=g)
    return TensorDict({"action": action, "last_action": last, "obs_id": torch.arange(n)}, [n])


def reference_rho(td, std=(0.1, 0.2), g_min=1e-3, lo=0.0, hi=100.0, bias=0.0):
    a, la = td["action"].double().numpy(), td["last_action"].double().numpy()
    logit = 2 * a[:, 0] - 3 * a[:, 1] + 0.5 * la[:, 0] + bias
    g = np.clip(1 / (1 + np.exp(-logit)), g_min, 1 - g_min)
    s = np.asarray(std)
    tau = np.prod(np.exp(-0.5 * ((a - la) / s) ** 2) / (s * np.sqrt(2 * np.pi)), axis=1)
    eta = 1.0 / (math.pi * 1.0)
    return np.clip(tau * (1 - g) / (g * eta), lo, hi)


def make_ir(disc, **kw):
    return ImportanceRatio(disc, LastActionGaussian((0.1, 0.2)), UniformBox.jackal(), **kw)


def test_rho_matches_formula_and_clipping():
    disc = discriminator()
    td = transitions()
    rho = make_ir(disc, rho_range=(0.0, 1e6)).compute_rho(td)
    np.testing.assert_allclose(rho.numpy(), reference_rho(td, hi=1e6), rtol=2e-4)
    rho = make_ir(disc, rho_range=(0.05, 3.0), g_min=0.2).compute_rho(td)
    ref = reference_rho(td, g_min=0.2, lo=0.05, hi=3.0)
    np.testing.assert_allclose(rho.numpy(), ref, rtol=2e-4)
    assert rho.min() >= 0.05 and rho.max() <= 3.0 and (ref == 3.0).any()
    # evaluating the discriminator in chunks changes nothing
    torch.testing.assert_close(make_ir(disc, rho_range=(0.05, 3.0), g_min=0.2, chunk_size=7).compute_rho(td), rho)


def test_outside_proposal_support_raises():
    td = transitions()
    td["action"][3, 1] = 2.0  # speed 2 m/s: eta = 0
    with pytest.raises(ValueError, match="outside the support"):
        make_ir(discriminator()).compute_rho(td)


@pytest.mark.parametrize("was_training", [True, False])
def test_train_mode_unchanged_and_not_a_submodule(was_training):
    disc = discriminator()
    disc.train(was_training)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), sampler=PrioritizedSampler(100, 1.0, 0.0), priority_key="rho")
    ir = make_ir(disc).attach(rb)  # append_transform(ir, invert=True) calls .eval() on the transform
    assert disc.training is was_training
    assert not ir.training
    assert all(p is not disc.module.bias for p in ir.parameters())
    td = transitions()
    rb.extend(td)
    assert disc.training is was_training
    # evaluated in eval mode (dropout off): the stored rho is deterministic and exact
    np.testing.assert_allclose(rb.storage[: len(td)]["rho"].numpy(), reference_rho(td), rtol=2e-4)


def test_stored_rho_is_write_time_value_and_rho_bar():
    disc = discriminator()
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(30), sampler=PrioritizedSampler(30, 1.0, 0.0), priority_key="rho", batch_size=8)
    ir = make_ir(disc).attach(rb)
    td = transitions(20)
    rb.extend(td)
    with torch.no_grad():
        disc.module.bias.fill_(5.0)  # a newer discriminator does not change stored rho
    sample = rb.sample()
    expected = reference_rho(td)[sample["obs_id"].numpy()]
    np.testing.assert_allclose(sample["rho"].numpy(), expected, rtol=2e-4)
    assert ir.rho_bar == pytest.approx(reference_rho(td).mean(), rel=1e-5)
    # FIFO: 20 more push out the oldest 10 of the first batch; rho_bar follows the content
    td2 = transitions(20, seed=1)
    rb.extend(td2)
    content = np.concatenate([reference_rho(td)[10:], reference_rho(td2, bias=5.0)])
    assert len(rb) == 30
    assert buffer_rho_bar(rb) == pytest.approx(content.mean(), rel=1e-4)
    assert ir.rho_bar == pytest.approx(content.mean(), rel=1e-4)


def test_sampling_frequency_proportional_to_rho():
    """Chi-square goodness of fit of PrioritizedSampler(alpha=1, beta=0) draws to rho / sum rho."""
    rho = torch.tensor([0.05, 0.2, 0.5, 1.0, 1.0, 2.0, 3.0, 5.0, 8.0, 0.3])
    n = rho.numel()
    replay = TransitionReplay(n, generator=torch.Generator().manual_seed(0))
    replay.extend(TensorDict({"item": torch.arange(n), "rho": rho}, [n]))
    draws = torch.cat([replay.sample(5000, "rho", with_next=False)["item"] for _ in range(40)])
    counts = torch.bincount(draws, minlength=n).double().numpy()
    expected = (rho / rho.sum()).double().numpy() * draws.numel()
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < stats.chi2.ppf(0.999, n - 1)
    # the weights are 1 (beta = 0) and rho comes back with the sample
    batch = replay.sample(64, "rho", with_next=False)
    torch.testing.assert_close(batch["rho"], rho[batch["item"]])
    # uniform mode ignores rho
    draws = torch.cat([replay.sample(5000, "uniform", with_next=False)["item"] for _ in range(20)])
    counts = torch.bincount(draws, minlength=n).double().numpy()
    exp_u = np.full(n, draws.numel() / n)
    assert ((counts - exp_u) ** 2 / exp_u).sum() < stats.chi2.ppf(0.999, n - 1)


def test_rho_ess_known_values_and_the_buffer_content():
    """Kish's (sum rho)^2 / (n sum rho^2): 1 for equal ratios, k/n when k share the weight."""
    assert rho_ess(torch.ones(4)) == pytest.approx(1.0)
    assert rho_ess(torch.tensor([4.0, 0.0, 0.0, 0.0])) == pytest.approx(0.25)
    assert rho_ess(torch.tensor([2.0, 2.0, 0.0, 0.0, 0.0])) == pytest.approx(0.4)
    assert rho_ess(torch.tensor([2.0, 1.0, 1.0])) == pytest.approx(16 / 18)  # 4^2 / (3 * 6)
    assert rho_ess(torch.tensor([3.0, 3.0, 3.0]) * 7) == pytest.approx(1.0)  # scale-free
    assert rho_ess(torch.zeros(3)) == 0.0
    with pytest.raises(ValueError, match="no importance ratios"):
        rho_ess(torch.zeros(0))
    # the replay's value follows its FIFO content: the two oldest of six are gone
    replay = TransitionReplay(4, generator=torch.Generator().manual_seed(0))
    with pytest.raises(RuntimeError, match="rho_ess: the buffer is empty"):
        replay.rho_ess
    rho = torch.tensor([9.0, 9.0, 1.0, 1.0, 3.0, 0.0])
    replay.extend(TensorDict({"item": torch.arange(6), "rho": rho}, [6]))
    assert replay.rho_ess == pytest.approx(25 / (4 * 11))  # (1+1+3+0)^2 / (4 * 11)
    torch.testing.assert_close(replay.stored_rho(), torch.tensor([3.0, 0.0, 1.0, 1.0]))  # ring order


def test_refresh_recomputes_rho_and_priorities():
    disc = discriminator()
    ir = make_ir(disc)
    replay = TransitionReplay(40, importance=ir, generator=torch.Generator().manual_seed(0))
    td = transitions(40)
    replay.extend(td)
    with torch.no_grad():
        disc.module.bias.fill_(-1.0)
    replay.refresh_rho()
    a, la = td["action"].double().numpy(), td["last_action"].double().numpy()
    logit = 2 * a[:, 0] - 3 * a[:, 1] + 0.5 * la[:, 0] - 1.0
    g = np.clip(1 / (1 + np.exp(-logit)), 1e-3, 1 - 1e-3)
    s = np.array([0.1, 0.2])
    tau = np.prod(np.exp(-0.5 * ((a - la) / s) ** 2) / (s * np.sqrt(2 * np.pi)), axis=1)
    ref = np.clip(tau * (1 - g) / (g / math.pi), 0, 100)
    np.testing.assert_allclose(replay.buffer.storage[:40]["rho"].numpy(), ref, rtol=2e-4)
    assert replay.rho_bar == pytest.approx(ref.mean(), rel=1e-4)
    # the sum tree follows: sampled frequencies match the refreshed rho
    draws = torch.cat([replay.sample(5000, "rho", with_next=False)["obs_id"] for _ in range(20)])
    counts = torch.bincount(draws, minlength=40).double().numpy()
    expected = ref / ref.sum() * draws.numel()
    keep = expected >= 5  # pool the rare items into one bin
    if (~keep).any():
        counts = np.append(counts[keep], counts[~keep].sum())
        expected = np.append(expected[keep], expected[~keep].sum())
    assert ((counts - expected) ** 2 / expected).sum() < stats.chi2.ppf(0.999, len(counts) - 1)


def test_bad_arguments():
    with pytest.raises(ValueError, match="g_min"):
        make_ir(discriminator(), g_min=0.6)
    with pytest.raises(ValueError, match="rho_range"):
        make_ir(discriminator(), rho_range=(1.0, 0.5))
    with pytest.raises(TypeError, match="log_prob"):
        ImportanceRatio(discriminator(), object(), UniformBox.jackal())


class KnownImageLogit(nn.Module):
    """logit = 2 steer - 3 target_speed + 0.5 last_steer + 0.7 speed
    + 1.5 (mean of the image's left half - mean of its right half) / 255:
    every input, the image's left-right orientation included, changes rho."""

    def forward(self, pixels, speed, last_action, action):
        w = pixels.shape[-1]
        img = pixels.float() / 255.0
        lr = img[..., : w // 2].mean((-3, -2, -1)) - img[..., w - w // 2:].mean((-3, -2, -1))
        return (2.0 * action[..., 0] - 3.0 * action[..., 1] + 0.5 * last_action[..., 0]
                + 0.7 * speed.reshape(lr.shape) + 1.5 * lr)


def test_offline_replay_extend_stores_the_formula_rho_for_plain_and_mirrored_rows(tmp_path):
    """OfflineReplay.extend(vindex) with an ImportanceRatio: stored rho = tau (1 - g) /
    (g eta), computed here by hand from the dataset rows, mirrored for odd virtual indices
    (image flipped left-right, steering and last steering negated)."""
    from gvfrl.data import OfflineReplay
    from gvfrl.data.synthetic import make_synthetic_dataset

    ds = make_synthetic_dataset(60, 6, 10, n_bags=3, seed=4, path=tmp_path / "data")
    disc = TensorDictModule(KnownImageLogit(), in_keys=["pixels", "speed", "last_action", "action"],
                            out_keys=["behavior_logit"])
    std = (0.5, 0.3)
    ir = ImportanceRatio(disc, LastActionGaussian(std), UniformBox.jackal(), rho_range=(0.0, 1e6))
    replay = OfflineReplay(ds, 200, importance=ir, flip=True)
    rows = replay.transition_rows()
    vindex = torch.stack([2 * rows, 2 * rows + 1], 1).reshape(-1)[torch.randperm(2 * len(rows))]
    replay.extend(vindex)
    stored = replay.stored()
    assert torch.equal(stored["vindex"], vindex)

    v = vindex.numpy()
    r, flipped = v >> 1, (v & 1).astype(bool)
    sign = np.where(flipped, -1.0, 1.0)
    pix = ds["pixels"].numpy()[r].astype(np.float64) / 255.0
    pix[flipped] = pix[flipped][..., ::-1]
    a = ds["action"].numpy()[r].astype(np.float64)
    la = ds["last_action"].numpy()[r].astype(np.float64)
    a[:, 0] *= sign
    la[:, 0] *= sign
    speed = ds["speed"].numpy()[r].astype(np.float64)
    lr = pix[..., :5].mean((1, 2, 3)) - pix[..., 5:].mean((1, 2, 3))
    logit = 2 * a[:, 0] - 3 * a[:, 1] + 0.5 * la[:, 0] + 0.7 * speed + 1.5 * lr
    g = np.clip(1 / (1 + np.exp(-logit)), 1e-3, 1 - 1e-3)
    s = np.asarray(std)
    tau = np.prod(np.exp(-0.5 * ((a - la) / s) ** 2) / (s * np.sqrt(2 * np.pi)), axis=1)
    ref = tau * (1 - g) / (g / math.pi)  # eta = 1 / (pi rad * 1 m/s)
    np.testing.assert_allclose(stored["rho"].numpy(), ref, rtol=2e-4)
    # the mirrored copies have their own rho (not the plain row's)
    plain = dict(zip(v[~flipped] >> 1, ref[~flipped]))
    assert all(abs(plain[k] - x) > 1e-3 * x for k, x in zip(v[flipped] >> 1, ref[flipped]))
    assert replay.rho_bar == pytest.approx(ref.mean(), rel=1e-4)


class SteerOnly(nn.Module):
    """A discriminator head reading the steering alone, as BehaviorNetwork(action_dims=[0])."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(1, 32), nn.Tanh(), nn.Linear(32, 1))

    def forward(self, action):
        return self.net(action[..., :1])


def test_a_tau_over_the_steering_gives_the_steering_ratio_whatever_the_speed():
    """Behavior: steer ~ N(0, 0.3^2), speed held exactly at 0.3 on 90% of the rows (an atom no
    Gaussian tau covers), else U[0, 1]. tau sets the steering only: N(0.1, 0.1^2) around the
    last steering. Exact answer: rho = N(a_s; 0.1, 0.1^2) / N(a_s; 0, 0.3^2) for every speed.
    The proposal's box is 2 rad wide in steering and 3 m/s in speed, so a density counted over
    both dimensions is off by 3, and a tau over both dimensions varies with the speed."""
    from gvfrl.objectives import BehaviorLoss
    torch.manual_seed(0)
    disc = TensorDictModule(SteerOnly(), in_keys=["action"], out_keys=["behavior_logit"])
    eta = UniformBox([-1.0, 0.0], [1.0, 3.0], dims=[0])
    loss = BehaviorLoss(disc, eta)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)

    def behavior(n):
        speed = torch.where(torch.rand(n) < 0.9, torch.full((n,), 0.3), torch.rand(n))
        return torch.stack([0.3 * torch.randn(n), speed], -1)

    for _ in range(800):
        out = loss(TensorDict({"action": behavior(512)}, [512]))
        optim.zero_grad()
        out["loss_behavior"].backward()
        optim.step()
    steer = torch.tensor([-0.1, 0.0, 0.1, 0.2, 0.3])
    normal = lambda x, m, s: torch.distributions.Normal(m, s).log_prob(x).exp()  # noqa: E731
    exact = normal(steer, 0.1, 0.1) / normal(steer, 0.0, 0.3)
    for speed in (0.3, 0.77):
        action = torch.stack([steer, torch.full_like(steer, speed)], -1)
        td = TensorDict({"action": action, "last_action": torch.tensor([0.1, 0.3]).expand(5, 2)}, [5])
        rho = ImportanceRatio(disc, LastActionGaussian((0.1, 0.1), dims=[0]), eta, rho_range=(0.0, 1e3)).compute_rho(td)
        torch.testing.assert_close(rho, exact, rtol=0.12, atol=0.0)
