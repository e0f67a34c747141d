"""Target policies tau and proposals eta: exact densities, supports, sampling moments."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from gvfrl.gvf.policies import FixedAction, Gaussian, LastActionGaussian, UniformBox, UniformPolicy


def test_uniform_box_jackal_density_and_support():
    eta = UniformBox.jackal()
    a = torch.tensor([[0.0, 0.5], [math.pi / 2, 1.0], [-1.6, 0.5], [0.0, -0.01]])
    lp = eta.log_prob(a)
    assert lp[:2].tolist() == pytest.approx([-math.log(math.pi)] * 2)
    assert lp[2] == -math.inf and lp[3] == -math.inf
    torch.manual_seed(0)
    s = eta.sample((20000,))
    assert s.shape == (20000, 2)
    assert (s[:, 0].abs() <= math.pi / 2).all() and ((s[:, 1] >= 0) & (s[:, 1] <= 1)).all()
    assert s.mean(0).tolist() == pytest.approx([0.0, 0.5], abs=0.02)
    assert s[:, 0].var().item() == pytest.approx(math.pi**2 / 12, rel=0.03)


def test_gaussians_match_torch_distributions():
    mean, std = torch.tensor([0.1, 0.3]), torch.tensor([0.2, 0.05])
    a = torch.randn(5, 2)
    ref = torch.distributions.Normal(mean, std).log_prob(a).sum(-1)
    torch.testing.assert_close(Gaussian(mean.tolist(), std.tolist()).log_prob(a), ref)
    torch.testing.assert_close(FixedAction(mean.tolist(), std.tolist()).log_prob(a), ref)
    td = TensorDict({"last_action": mean.expand(5, 2).clone()}, [5])
    torch.testing.assert_close(LastActionGaussian(std.tolist()).log_prob(a, td), ref)
    torch.manual_seed(0)
    s = Gaussian(mean.tolist(), std.tolist()).sample((20000,))
    torch.testing.assert_close(s.mean(0), mean, atol=0.01, rtol=0)
    torch.testing.assert_close(s.std(0), std, atol=0.01, rtol=0)


def test_last_action_gaussian_is_centred_on_each_last_action():
    tau = LastActionGaussian((0.1, 0.1))
    td = TensorDict({"last_action": torch.tensor([[0.5, 0.2], [-0.5, 0.4]])}, [2])
    at_last = tau.log_prob(td["last_action"].clone(), td)
    peak = -2 * math.log(0.1 * math.sqrt(2 * math.pi))
    assert at_last.tolist() == pytest.approx([peak, peak], rel=1e-6)
    swapped = tau.log_prob(td["last_action"].flip(0), td)
    assert (swapped < at_last - 40).all()
    with pytest.raises(KeyError, match="last_action"):
        tau.log_prob(torch.zeros(2, 2), TensorDict({}, [2]))


def test_uniform_policy_and_bad_arguments():
    pol = UniformPolicy([-1.0, 0.0], [1.0, 0.5])
    assert pol.log_prob(torch.tensor([[0.0, 0.25]])).item() == pytest.approx(-math.log(1.0))
    with pytest.raises(ValueError, match="must exceed low"):
        UniformBox([0.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="std must be > 0"):
        LastActionGaussian((0.1, 0.0))
    with pytest.raises(ValueError, match="trailing dimension of size 2"):
        UniformBox.jackal().log_prob(torch.zeros(3, 1))
