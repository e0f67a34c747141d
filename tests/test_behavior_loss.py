"""TorchRL-style tests of BehaviorLoss: relabelling, exact BCE, keys, reductions, state_dict."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from gvfrl.gvf.policies import UniformBox
from gvfrl.objectives import BehaviorLoss

pytestmark = [pytest.mark.filterwarnings("error"), pytest.mark.usefixtures("one_torch_thread")]

B = 10



class ActionLogit(nn.Module):
    """logit = w . [observation, action] + b."""

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(5, 1)

    def forward(self, observation, action):
        return self.linear(torch.cat([observation, action], -1))


def disc(seed=0, action_key="action", out_key="behavior_logit"):
    torch.manual_seed(seed)
    return TensorDictModule(ActionLogit(), in_keys=["observation", action_key], out_keys=[out_key])


def data(action_key="action"):
    g = torch.Generator().manual_seed(0)
    # recorded actions far outside the proposal box: easy to tell which were replaced
    return TensorDict({"observation": torch.randn(B, 3, generator=g), action_key: 5.0 + torch.rand(B, 2, generator=g)}, [B])


def test_relabel_replaces_half_with_proposal_samples():
    loss = BehaviorLoss(disc(), UniformBox.jackal())
    td = data()
    out = loss.relabel(td)
    label = out["behavior_label"]
    assert label.sum().item() == B // 2
    kept = label == 1
    assert torch.equal(out["action"][kept], td["action"][kept])
    replaced = out["action"][~kept]
    assert (replaced[:, 0].abs() <= math.pi / 2).all() and ((replaced[:, 1] >= 0) & (replaced[:, 1] <= 1)).all()
    assert torch.equal(out["observation"], td["observation"])  # same states
    assert torch.equal(td["action"], data()["action"])  # input untouched


def test_bce_value_is_exact():
    loss = BehaviorLoss(disc(), UniformBox.jackal(), reduction="none")
    torch.manual_seed(3)
    per = loss(data())["loss_behavior"]
    torch.manual_seed(3)
    batch = loss.relabel(data())
    w = loss.discriminator.module.linear.weight.detach().double().numpy()[0]
    b = loss.discriminator.module.linear.bias.detach().double().item()
    x = np.concatenate([batch["observation"].double().numpy(), batch["action"].double().numpy()], 1)
    z = batch["behavior_label"].double().numpy()
    g = 1 / (1 + np.exp(-(x @ w + b)))
    np.testing.assert_allclose(per.detach().numpy(), -(z * np.log(g) + (1 - z) * np.log(1 - g)), rtol=1e-5)


def test_reductions():
    td = data()
    vals = {}
    for red in ("none", "mean", "sum"):
        torch.manual_seed(1)
        vals[red] = BehaviorLoss(disc(), UniformBox.jackal(), reduction=red)(td)["loss_behavior"]
    assert vals["none"].shape == (B,)
    torch.testing.assert_close(vals["mean"], vals["none"].mean())
    torch.testing.assert_close(vals["sum"], vals["none"].sum())


def test_set_keys_and_unknown_key():
    loss = BehaviorLoss(disc(action_key="act", out_key="g"), UniformBox.jackal())
    loss.set_keys(action="act", logit="g")
    td = data(action_key="act")
    out = loss(td)
    assert out["loss_behavior"].ndim == 0 and 0.0 <= out["accuracy"].item() <= 1.0
    assert "act" in loss.in_keys
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(cumulant="c")


def test_state_dict_round_trip_and_gradients():
    a, b = BehaviorLoss(disc(0), UniformBox.jackal()), BehaviorLoss(disc(1), UniformBox.jackal())
    b.load_state_dict(a.state_dict())
    torch.manual_seed(5)
    la = a(data())["loss_behavior"]
    torch.manual_seed(5)
    lb = b(data())["loss_behavior"]
    torch.testing.assert_close(la, lb)
    la.backward()
    assert a.discriminator.module.linear.weight.grad is not None


def test_learns_g_equal_mu_over_mu_plus_eta():
    """1-D actions: mu = U[0, 0.5], eta = U[0, 1] -> g* = 2/3 on [0, 0.5], 0 above."""
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(1, 32), nn.Tanh(), nn.Linear(32, 1))
    module = TensorDictModule(net, in_keys=["action"], out_keys=["behavior_logit"])
    loss = BehaviorLoss(module, UniformBox([0.0], [1.0]))
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)
    for _ in range(600):
        td = TensorDict({"action": 0.5 * torch.rand(256, 1)}, [256])
        out = loss(td)
        optim.zero_grad()
        out["loss_behavior"].backward()
        optim.step()
    with torch.no_grad():
        g = torch.sigmoid(net(torch.tensor([[0.05], [0.2], [0.3], [0.75], [0.9]]))).squeeze(-1)
    np.testing.assert_allclose(g[:3].numpy(), 2 / 3, atol=0.05)
    assert (g[3:] < 0.1).all()


def test_bad_arguments():
    with pytest.raises(ValueError, match="proposal_fraction"):
        BehaviorLoss(disc(), UniformBox.jackal(), proposal_fraction=1.0)
    with pytest.raises(TypeError, match="sample"):
        BehaviorLoss(disc(), object())
    loss = BehaviorLoss(disc(), UniformBox.jackal())
    with pytest.raises(KeyError, match="action"):
        loss(data().exclude("action"))


@pytest.mark.parametrize("reduction", ["none", "mean"])
def test_renamed_keys_give_the_default_keys_loss(reduction):
    """set_keys(action=..., logit=..., label=...) on renamed data: the same value as the
    default keys on the original data (same discriminator weights, same relabelling draw)."""
    default = BehaviorLoss(disc(seed=4), UniformBox.jackal(), reduction=reduction)
    renamed = BehaviorLoss(disc(seed=4, action_key="act", out_key="g"), UniformBox.jackal(),
                           reduction=reduction)
    renamed.set_keys(action="act", logit="g", label="is_data")
    td = data()
    td_renamed = td.clone().rename_key_("action", "act")
    torch.manual_seed(11)
    want = default(td)
    torch.manual_seed(11)
    got = renamed(td_renamed)
    for key in ("loss_behavior", "accuracy", "g_data", "g_proposal"):
        torch.testing.assert_close(got[key], want[key], rtol=0, atol=0)
    torch.manual_seed(11)
    batch = renamed.relabel(td_renamed)
    assert "is_data" in batch.keys() and "behavior_label" not in batch.keys()
    assert "act" in batch.keys() and "action" not in batch.keys()
    assert renamed.in_keys == ["observation", "act"]


def test_a_wrong_key_raises_naming_it():
    loss = BehaviorLoss(disc(action_key="act", out_key="g"), UniformBox.jackal())
    loss.set_keys(action="act", logit="logit_typo")
    with pytest.raises(KeyError, match="logit_typo"):
        loss(data(action_key="act"))
    loss.set_keys(action="action_typo", logit="g")
    with pytest.raises(KeyError, match="action_typo"):
        loss(data(action_key="act"))
