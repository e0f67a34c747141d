"""Networks: shapes for both image sizes, channels_last equivalence, psi layout, input checks."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from gvfrl.modules import (
    LIGHT_CHANNELS,
    ImageStateEncoder,
    PredictiveRepresentation,
    make_behavior_discriminator,
    make_gvf_predictor,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")



def state(b, h, w, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (b, 1, h, w), dtype=torch.uint8, generator=g),
            "speed": torch.rand(b, 1, generator=g),
            "last_action": torch.rand(b, 2, generator=g) - 0.5,
            "action": torch.rand(b, 2, generator=g),
        },
        [b],
    )


@pytest.mark.parametrize("hw,conv_hw", [((60, 120), (4, 8)), ((64, 128), (4, 8)), ((30, 50), (2, 4))])
def test_encoder_sizes(hw, conv_hw):
    enc = ImageStateEncoder(*hw, channels=LIGHT_CHANNELS)
    assert enc.conv_out_shape == (LIGHT_CHANNELS[-1], *conv_hw)
    td = state(3, *hw)
    feats = enc(td["pixels"], td["speed"], td["last_action"])
    assert feats.shape == (3, enc.out_features)
    # the low-dimensional state is appended unchanged (signs kept)
    torch.testing.assert_close(feats[:, -3:], torch.cat([td["speed"], td["last_action"]], -1))


def test_gvf_predictor_and_discriminator_shapes_and_batch_dims():
    pred = make_gvf_predictor(60, 120, 10, light=True)
    disc = make_behavior_discriminator(60, 120, light=True)
    td = state(4, 60, 120)
    assert pred(td.clone())["phi"].shape == (4, 10)
    assert disc(td.clone())["behavior_logit"].shape == (4, 1)
    nested = state(6, 60, 120).reshape(2, 3)
    assert pred(nested)["phi"].shape == (2, 3, 10)


def test_channels_last_gives_the_same_function():
    torch.manual_seed(0)
    a = make_gvf_predictor(60, 120, 8, light=True, channels_last=False)
    b = make_gvf_predictor(60, 120, 8, light=True, channels_last=True)
    b.load_state_dict(a.state_dict())
    td = state(5, 60, 120)
    torch.testing.assert_close(a(td.clone())["phi"], b(td.clone())["phi"], rtol=1e-4, atol=1e-5)
    # uint8 input equals the same image given as floats in [0, 1]
    f = td.clone()
    f["pixels"] = td["pixels"].float() / 255
    torch.testing.assert_close(a(f)["phi"], a(td.clone())["phi"])


def test_paper_sized_is_bigger_than_light():
    def n(m):
        return sum(p.numel() for p in m.parameters())

    assert n(make_gvf_predictor(60, 120, 8)) > 2 * n(make_gvf_predictor(60, 120, 8, light=True))


def test_psi_layout():
    pred = make_gvf_predictor(60, 120, 8, light=True)
    rep = PredictiveRepresentation(pred)
    td = rep(state(3, 60, 120))
    psi = td["psi"]
    assert psi.shape == (3, 11)
    torch.testing.assert_close(psi[:, :8], td["phi"])
    torch.testing.assert_close(psi[:, 8], td["last_action"][:, 0])  # last steer
    torch.testing.assert_close(psi[:, 9], td["last_action"][:, 1])  # last target speed
    torch.testing.assert_close(psi[:, 10], td["speed"][:, 0])
    assert not psi.requires_grad  # frozen predictor


def test_bad_shapes_are_named():
    enc = ImageStateEncoder(60, 120)
    td = state(2, 64, 128)
    with pytest.raises(ValueError, match=r"'pixels' must have shape \(\*B, 1, 60, 120\)"):
        enc(td["pixels"], td["speed"], td["last_action"])
    td = state(2, 60, 120)
    with pytest.raises(ValueError, match="concatenate to 3"):
        enc(td["pixels"], td["speed"], td["action"][:, :1])


@pytest.mark.parametrize("autocast", [False, True])
def test_mlp_no_grad_equals_the_module(autocast):
    """The fused Linear+ReLU inference path computes what the Sequential computes."""
    from torch import nn

    from gvfrl.modules.networks import mlp, mlp_no_grad

    torch.manual_seed(0)
    net = nn.Sequential(*mlp([13, 64, 64, 2]), nn.Tanh())
    x = torch.randn(50, 13)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
        ref, out = net(x), mlp_no_grad(net, x)
    assert out.dtype == ref.dtype and out.shape == (50, 2)
    tol = 2e-2 if autocast else 1e-6  # bfloat16: a few ulps of rounding-order difference
    assert torch.allclose(out.float(), ref.float(), atol=tol, rtol=tol)
    # with gradients enabled it is the module itself (autograd graph intact)
    y = mlp_no_grad(net, x)
    assert y.requires_grad and torch.equal(y, net(x))


def test_keep_freed_memory_applies_once_and_honours_the_opt_out(monkeypatch):
    import gvfrl.malloc as m

    monkeypatch.setattr(m, "_applied", None)
    monkeypatch.setenv("GVFRL_MALLOC", "default")
    assert m.keep_freed_memory() is False  # opted out: nothing changed
    monkeypatch.setattr(m, "_applied", None)
    monkeypatch.delenv("GVFRL_MALLOC")
    assert m.keep_freed_memory() is True  # glibc (this project's machines)
    assert m.keep_freed_memory() is True  # idempotent
    env = m.glibc_env()
    assert env["MALLOC_MMAP_THRESHOLD_"] == str(32 * 1024 * 1024)


def test_keep_freed_memory_is_a_config_switch_on_at_the_paper_scale():
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from gvfrl.pipeline import _register

    _register()
    conf = Path(__file__).parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        assert compose("pipeline").keep_freed_memory is False  # the demo: light networks
        assert compose("pipeline", overrides=["+experiment=paper"]).keep_freed_memory is True
        res = compose("pipeline", overrides=["+experiment=results"])
        assert list(res.train_seeds) == [0, 1, 2] and res.check_predictions and res.notice == ""
        assert compose("pipeline").notice.startswith("At this demo scale")
        assert compose("train", overrides=["+experiment=torcs_paper"]).keep_freed_memory is True


def test_behavior_network_reads_only_its_action_dims():
    torch.manual_seed(0)
    disc = make_behavior_discriminator(12, 24, light=True, action_dims=[0])
    assert disc.module.head[0].in_features == disc.module.encoder.out_features + 1
    td = state(4, 12, 24, seed=1)
    logit = disc(td.clone())["behavior_logit"]
    moved = td.clone()
    moved["action"][:, 1] += 5.0
    torch.testing.assert_close(disc(moved)["behavior_logit"], logit)
    moved["action"][:, 0] += 1.0
    assert not torch.allclose(disc(moved)["behavior_logit"], logit)
