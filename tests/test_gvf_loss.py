"""TorchRL-style tests of GVFLoss: exact TD targets, gradients, keys, reductions, state_dict."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from gvfrl.modules import make_behavior_discriminator, make_gvf_predictor
from gvfrl.objectives import BehaviorLoss, GVFLoss
from gvfrl.gvf.policies import UniformBox
from torchrl.objectives import SoftUpdate

pytestmark = [pytest.mark.filterwarnings("error"), pytest.mark.usefixtures("one_torch_thread")]

GAMMAS = [0.0, 0.5, 0.9]
B, D = 7, 4



def linear_predictor(n_phi=2 * len(GAMMAS), out_key="phi", seed=0):
    torch.manual_seed(seed)
    return TensorDictModule(nn.Linear(D, n_phi), in_keys=["observation"], out_keys=[out_key])


def batch(seed=0, terminated=None, keys=None):
    g = torch.Generator().manual_seed(seed)
    keys = keys or {}
    term = torch.zeros(B, 1, dtype=torch.bool) if terminated is None else terminated
    return TensorDict(
        {
            "observation": torch.randn(B, D, generator=g),
            keys.get("rho", "rho"): torch.rand(B, generator=g) * 3,
            "next": {
                "observation": torch.randn(B, D, generator=g),
                keys.get("cumulant", "cumulant"): torch.randn(B, 2, generator=g),
                keys.get("terminated", "terminated"): term,
            },
        },
        [B],
    )


def reference(predictor, td, gammas=GAMMAS, scale=True, cum="cumulant", term="terminated"):
    """Numpy TD errors (B, n_phi) from the predictor's weights."""
    w = predictor.module.weight.detach().double().numpy()
    b = predictor.module.bias.detach().double().numpy()
    x, x1 = td["observation"].double().numpy(), td["next", "observation"].double().numpy()
    c = td["next", cum].double().numpy()
    cont = 1.0 - td["next", term].double().numpy().reshape(-1)
    phi, phi1 = x @ w.T + b, x1 @ w.T + b
    delta = np.zeros_like(phi)
    n_g = len(gammas)
    for k in range(2):
        for j, gam in enumerate(gammas):
            i = k * n_g + j  # cumulant-major
            sc = 1 - gam if scale else 1.0
            delta[:, i] = sc * c[:, k] + gam * cont * phi1[:, i] - phi[:, i]
    return delta


@pytest.mark.parametrize("scale", [True, False])
@pytest.mark.parametrize("fuse_next", [False, True])
def test_td_error_matches_reference(scale, fuse_next):
    pred = linear_predictor()
    loss = GVFLoss(pred, gammas=GAMMAS, correction="none", scale_cumulant=scale, fuse_next=fuse_next)
    td = batch(terminated=torch.tensor([[True], [False]] * 3 + [[False]]))
    out = loss(td)
    delta = reference(pred, td, scale=scale)
    np.testing.assert_allclose(td["td_error"].numpy(), (delta**2).mean(1), rtol=1e-5)
    np.testing.assert_allclose(out["td_errors"].numpy(), (delta**2).mean(0), rtol=1e-5)
    np.testing.assert_allclose(out["loss_gvf"].item(), (delta**2).sum(1).mean(), rtol=1e-5)


def test_gradient_is_semi_gradient():
    """d loss / dW = -2 mean_i sum_k delta_ik x_i (phi(s') detached), exactly."""
    pred = linear_predictor()
    loss = GVFLoss(pred, gammas=GAMMAS, correction="none")
    td = batch()
    loss(td)["loss_gvf"].backward()
    delta = reference(pred, td)
    x = td["observation"].double().numpy()
    expected = -2.0 * delta.T @ x / B
    np.testing.assert_allclose(pred.module.weight.grad.double().numpy(), expected, rtol=1e-4, atol=1e-6)


def test_corrections_and_reductions():
    pred = linear_predictor()
    td = batch()
    per_sample = (reference(pred, td) ** 2).sum(1)
    none = GVFLoss(pred, gammas=GAMMAS, correction="none", reduction="none")(td)["loss_gvf"]
    np.testing.assert_allclose(none.detach().numpy(), per_sample, rtol=1e-5)
    total = GVFLoss(pred, gammas=GAMMAS, correction="none", reduction="sum")(td)["loss_gvf"]
    np.testing.assert_allclose(total.item(), per_sample.sum(), rtol=1e-5)
    w = GVFLoss(pred, gammas=GAMMAS, correction="weighting")(td)["loss_gvf"]
    np.testing.assert_allclose(w.item(), (td["rho"].numpy() * per_sample).mean(), rtol=1e-5)
    res = GVFLoss(pred, gammas=GAMMAS, correction="resampling", rho_bar=2.5)
    out = res(td)
    np.testing.assert_allclose(out["loss_gvf"].item(), 2.5 * per_sample.mean(), rtol=1e-5)
    assert out["rho_bar"].item() == pytest.approx(2.5)
    # a rho_bar in the input wins over the attribute
    out = res(td.clone().set("rho_bar", torch.full((B,), 4.0)))
    np.testing.assert_allclose(out["loss_gvf"].item(), 4.0 * per_sample.mean(), rtol=1e-5)


def test_resampling_without_rho_bar_raises():
    loss = GVFLoss(linear_predictor(), gammas=GAMMAS, correction="resampling")
    with pytest.raises(ValueError, match="rho_bar"):
        loss(batch())


def test_set_keys_renames_and_unknown_raises():
    pred = linear_predictor(out_key="pred")
    loss = GVFLoss(pred, gammas=GAMMAS, correction="weighting")
    loss.set_keys(cumulant="c", terminated="term", phi="pred", rho="w", priority="prio")
    td = batch(keys={"cumulant": "c", "terminated": "term", "rho": "w"})
    out = loss(td)
    delta = reference(pred, td, cum="c", term="term")
    np.testing.assert_allclose(td["prio"].numpy(), (delta**2).mean(1), rtol=1e-5)
    np.testing.assert_allclose(out["loss_gvf"].item(), (td["w"].numpy() * (delta**2).sum(1)).mean(), rtol=1e-5)
    assert ("next", "c") in loss.in_keys and "w" in loss.in_keys
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(reward="r")


def test_state_dict_round_trip():
    a = GVFLoss(linear_predictor(seed=0), gammas=GAMMAS, correction="none")
    b = GVFLoss(linear_predictor(seed=1), gammas=GAMMAS, correction="none")
    td = batch()
    assert a(td.clone())["loss_gvf"].item() != pytest.approx(b(td.clone())["loss_gvf"].item())
    b.load_state_dict(a.state_dict())
    assert a(td.clone())["loss_gvf"].item() == pytest.approx(b(td.clone())["loss_gvf"].item(), rel=1e-7)
    assert torch.equal(b.gammas, torch.tensor(GAMMAS))


def test_delayed_target_params_and_soft_update():
    pred = linear_predictor()
    loss = GVFLoss(pred, gammas=GAMMAS, correction="none", delay_predictor=True)
    updater = SoftUpdate(loss, tau=0.25)
    optim = torch.optim.SGD(loss.parameters(), lr=0.1)
    target0 = loss.target_predictor_params.clone()
    loss(batch())["loss_gvf"].backward()
    optim.step()
    assert (loss.target_predictor_params == target0).all()  # untouched by the online step
    assert not (loss.predictor_params == target0).all()
    # the TD target reads phi(s') from the target parameters
    td = batch(seed=3)
    loss(td)
    wt, bt = target0["module", "weight"].double().numpy(), target0["module", "bias"].double().numpy()
    w, b = pred.module.weight.detach().double().numpy(), pred.module.bias.detach().double().numpy()
    x, x1 = td["observation"].double().numpy(), td["next", "observation"].double().numpy()
    c = td["next", "cumulant"].double().numpy()
    gam = np.tile(np.asarray(GAMMAS), 2)
    y = np.repeat(c, len(GAMMAS), axis=1) * (1 - gam) + gam * (x1 @ wt.T + bt)
    np.testing.assert_allclose(td["td_error"].numpy(), ((y - (x @ w.T + b)) ** 2).mean(1), rtol=1e-5)
    updater.step()
    expected = target0.apply(lambda t, o: 0.75 * t + 0.25 * o, loss.predictor_params.data)
    for key, value in expected.items(True, True):
        torch.testing.assert_close(loss.target_predictor_params.get(key), value)


def test_gradients_reach_only_own_network():
    h, w = 16, 32
    pred = make_gvf_predictor(h, w, 8, light=True)
    disc = make_behavior_discriminator(h, w, light=True)
    gvf = GVFLoss(pred, gammas=[0.0, 0.5, 0.9, 0.95], correction="weighting")
    beh = BehaviorLoss(disc, UniformBox.jackal())
    g = torch.Generator().manual_seed(0)

    def state():
        return {
            "pixels": torch.randint(0, 256, (B, 1, h, w), dtype=torch.uint8, generator=g),
            "speed": torch.rand(B, 1, generator=g),
            "last_action": torch.rand(B, 2, generator=g),
        }

    td = TensorDict(
        {**state(), "action": torch.rand(B, 2, generator=g), "rho": torch.ones(B),
         "next": {**state(), "cumulant": torch.rand(B, 2, generator=g), "terminated": torch.zeros(B, 1, dtype=torch.bool)}},
        [B],
    )
    gvf(td)["loss_gvf"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in pred.parameters())
    assert all(p.grad is None for p in disc.parameters())
    pred.zero_grad(set_to_none=True)
    beh(td)["loss_behavior"].backward()
    assert all(p.grad is not None for p in disc.parameters())
    assert all(p.grad is None for p in pred.parameters())


def test_bad_inputs_raise_clearly():
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        GVFLoss(linear_predictor(), gammas=[0.5, 1.0])
    with pytest.raises(ValueError, match="correction"):
        GVFLoss(linear_predictor(), gammas=GAMMAS, correction="bogus")
    loss = GVFLoss(linear_predictor(n_phi=5), gammas=GAMMAS, correction="none")
    with pytest.raises(ValueError, match="n_cumulants \\* n_gammas"):
        loss(batch())
    loss = GVFLoss(linear_predictor(), gammas=GAMMAS, correction="none")
    with pytest.raises(KeyError, match="cumulant"):
        loss(batch().exclude(("next", "cumulant")))


def _image_batch(h, w, seed=0):
    g = torch.Generator().manual_seed(seed)

    def state():
        return {"pixels": torch.randint(0, 256, (B, 1, h, w), dtype=torch.uint8, generator=g),
                "speed": torch.rand(B, 1, generator=g), "last_action": torch.rand(B, 2, generator=g)}

    return TensorDict(
        {**state(), "action": torch.rand(B, 2, generator=g), "rho": torch.ones(B),
         "next": {**state(), "cumulant": torch.rand(B, 2, generator=g) * 2 - 1,
                  "terminated": torch.zeros(B, 1, dtype=torch.bool)}}, [B])


def test_bf16_autocast_matches_fp32_within_bfloat16_precision():
    """precision: bf16 changes only the networks' arithmetic: the loss, the outputs' dtype and
    the gradient direction stay those of float32 within bfloat16's ~3 significant digits."""
    h, w = 16, 32
    torch.manual_seed(0)
    pred = make_gvf_predictor(h, w, 8, light=True)
    disc = make_behavior_discriminator(h, w, light=True)
    td = _image_batch(h, w)
    results = {}
    for dtype in (None, torch.bfloat16):
        gvf = GVFLoss(pred, gammas=[0.0, 0.5, 0.9, 0.95], correction="weighting", autocast_dtype=dtype)
        beh = BehaviorLoss(disc, UniformBox.jackal(), autocast_dtype=dtype)
        pred.zero_grad(set_to_none=True)
        disc.zero_grad(set_to_none=True)
        out = gvf(td.clone())
        out["loss_gvf"].backward()
        torch.manual_seed(1)  # the same relabelling draw
        bout = beh(td.clone())
        bout["loss_behavior"].backward()
        assert out["loss_gvf"].dtype == torch.float32 and bout["loss_behavior"].dtype == torch.float32
        grads = torch.cat([p.grad.flatten() for p in [*pred.parameters(), *disc.parameters()]])
        results[dtype] = (out["loss_gvf"].item(), bout["loss_behavior"].item(), grads)
    (l32, b32, g32), (l16, b16, g16) = results[None], results[torch.bfloat16]
    assert l16 == pytest.approx(l32, rel=3e-2) and b16 == pytest.approx(b32, rel=3e-2)
    assert l16 != l32  # bf16 really ran
    assert torch.nn.functional.cosine_similarity(g32, g16, dim=0) > 0.99
    with pytest.raises(ValueError, match="autocast_dtype"):
        GVFLoss(pred, gammas=[0.5], autocast_dtype=torch.float64)


def test_trainer_precision_is_validated():
    from gvfrl.gvf.trainer import GVFTrainConfig
    with pytest.raises(ValueError, match="GVFTrainConfig.precision"):
        GVFTrainConfig(precision="fp16")


def test_hydra_section_errors_name_the_config_path():
    from gvfrl.agents.offline_config import BCQSection, GVFSection, bcq_train_config, gvf_train_config
    from omegaconf import OmegaConf
    gvf = OmegaConf.structured(GVFSection())
    gvf.precision = "fp16"
    with pytest.raises(ValueError, match=r"algo\.gvf: GVFTrainConfig\.precision"):
        gvf_train_config(gvf, seed=0)
    bcq = OmegaConf.structured(BCQSection())
    bcq.batch_size = 0
    with pytest.raises(ValueError, match=r"algo\.bcq: BCQTrainConfig\.batch_size"):
        bcq_train_config(bcq, seed=0)
