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


def test_densities_over_some_action_dimensions():
    """tau and eta over dims=[0]: the steering's 1-D densities, blind to the speed."""
    std = (0.1, 0.3)
    tau = LastActionGaussian(std, dims=[0])
    last = torch.tensor([[0.2, 0.3], [-0.4, 0.5]])
    td = TensorDict({"last_action": last}, [2])
    a = torch.tensor([[0.25, 0.9], [-0.1, 0.5]])
    ref = torch.distributions.Normal(last[:, 0], 0.1).log_prob(a[:, 0])
    torch.testing.assert_close(tau.log_prob(a, td), ref)
    moved = a.clone()
    moved[:, 1] = torch.tensor([-3.0, 7.0])  # any speed: the same density
    torch.testing.assert_close(tau.log_prob(moved, td), ref)
    assert tau.truth_std() == pytest.approx([0.1, 0.0]) and LastActionGaussian(std).truth_std() == pytest.approx([0.1, 0.3])
    assert LastActionGaussian(std, dims=[1, 0]).dims is None  # every dimension: the joint density
    eta = UniformBox([-1.0, 0.0], [1.0, 4.0], dims=[0])
    assert eta.log_prob(a).tolist() == pytest.approx([-math.log(2.0)] * 2)
    assert eta.log_prob(torch.tensor([[0.0, 9.0]])).item() == pytest.approx(-math.log(2.0))
    assert eta.log_prob(torch.tensor([[1.5, 1.0]])).item() == -math.inf
    assert UniformBox([-1.0, 0.0], [1.0, 4.0]).log_prob(a).tolist() == pytest.approx([-math.log(8.0)] * 2)
    assert eta.sample((3,)).shape == (3, 2)  # samples keep every dimension
    for bad in ([], [2], [0, 0], [-1]):
        with pytest.raises(ValueError, match="dims must be distinct action indices"):
            LastActionGaussian(std, dims=bad)
