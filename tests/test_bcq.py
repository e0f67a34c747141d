"""Tests of gvfrl.objectives.BCQLoss, the BCQ networks and BCQPolicy (TorchRL loss-test style)."""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import SoftUpdate

from gvfrl.agents import BCQPerturbation, BCQPolicy, BCQTwinCritic, BCQVAE, make_bcq_networks
from gvfrl.objectives import BCQLoss, FusedSoftUpdate

pytestmark = pytest.mark.filterwarnings("error")

S, A, B, N = 3, 2, 8, 5
LOW = torch.tensor([-math.pi / 2, 0.1])
HIGH = torch.tensor([math.pi / 2, 0.6])


def make_data(batch=B, state_key="psi", seed=0, image=False):
    g = torch.Generator().manual_seed(seed)
    act = LOW + (HIGH - LOW) * torch.rand(batch, A, generator=g)

    def obs():
        if image:
            return {
                "pixels": torch.randint(0, 256, (batch, 1, 8, 12), dtype=torch.uint8, generator=g),
                "speed": torch.rand(batch, 1, generator=g),
                "last_action": torch.rand(batch, A, generator=g),
            }
        return {state_key: torch.randn(batch, S, generator=g)}

    nxt = obs()
    nxt.update(
        reward=torch.randn(batch, 1, generator=g),
        done=torch.zeros(batch, 1, dtype=torch.bool),
        terminated=(torch.rand(batch, 1, generator=g) < 0.3),
    )
    return TensorDict({**obs(), "action": act, "next": nxt}, [batch])


def make_loss(state_dim=S, updater=True, **kwargs):
    torch.manual_seed(0)
    nets = make_bcq_networks(state_dim, LOW, HIGH, hidden=16, latent_dim=2)
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, bounds=(LOW, HIGH), num_action_samples=N, **kwargs)
    loss.make_value_estimator(gamma=0.9)
    if updater:
        SoftUpdate(loss, tau=0.005)
    return loss, nets


class TinyConv(nn.Module):
    """Tiny E2E extractor: conv on a 1x8x12 image, concatenated with speed and last action."""

    def __init__(self):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(1, 4, 3, 2), nn.ReLU(), nn.Flatten(), nn.Linear(4 * 3 * 5, 5))

    def forward(self, pixels, speed, last_action):
        return torch.cat([self.conv(pixels.float() / 255.0), speed, last_action], -1)


def make_extractor():
    return TensorDictModule(TinyConv(), in_keys=["pixels", "speed", "last_action"], out_keys=["psi"])


# ---------------------------------------------------------------- outputs
def test_forward_keys_shapes_and_priority():
    loss, _ = make_loss()
    td = make_data()
    out = loss(td)
    for key in ("loss_vae", "loss_qvalue", "loss_actor"):
        assert out[key].shape == () and out[key].requires_grad
    for key in ("pred_value", "target_value", "state_action_value_actor", "kl", "recon"):
        assert out[key].shape == () and not out[key].requires_grad
    assert td["td_error"].shape == (B,) and (td["td_error"] >= 0).all()


def test_multi_dim_batch_is_flattened_and_priority_keeps_shape():
    loss, _ = make_loss()
    td = make_data(batch=6).reshape(2, 3)
    out = loss(td)
    assert td["td_error"].shape == (2, 3)
    assert out["loss_qvalue"].shape == ()


# ---------------------------------------------------------------- gradient isolation
def _grad_owners(loss, term, td):
    loss.zero_grad(set_to_none=True)
    loss(td)[term].backward()
    owners = set()
    for name, p in loss.named_parameters():
        if p.grad is not None and p.grad.abs().sum() > 0:
            owners.add(name.split(".")[0].replace("_params", ""))
    return owners


@pytest.mark.parametrize(
    "term, owner", [("loss_vae", "vae_network"), ("loss_qvalue", "qvalue_network"), ("loss_actor", "actor_network")]
)
def test_each_term_reaches_only_its_network(term, owner):
    loss, _ = make_loss()
    assert _grad_owners(loss, term, make_data()) == {owner}


@pytest.mark.parametrize(
    "extractor_losses, trains",
    [
        (("vae", "qvalue"), {"loss_vae", "loss_qvalue"}),
        (("actor",), {"loss_actor"}),
        ((), set()),
    ],
)
def test_shared_extractor_gradients(extractor_losses, trains):
    extractor = make_extractor()
    loss, _ = make_loss(state_dim=5 + 1 + A, feature_extractor=extractor, extractor_losses=extractor_losses)
    loss.set_keys(state="psi")
    td = make_data(image=True)
    owners_of = {"loss_vae": "vae_network", "loss_qvalue": "qvalue_network", "loss_actor": "actor_network"}
    for term, owner in owners_of.items():
        owners = _grad_owners(loss, term, td)
        expected = {owner, "feature_extractor"} if term in trains else {owner}
        assert owners == expected, (term, owners)


def test_frozen_extractor_single_pass_matches_two_passes():
    extractor = make_extractor()
    loss, _ = make_loss(state_dim=8, feature_extractor=extractor, extractor_losses=())
    td = make_data(image=True)
    s, s2 = loss.states(td)
    with torch.no_grad():
        ref_s = extractor(td.select(*extractor.in_keys))["psi"]
        ref_s2 = extractor(td["next"].select(*extractor.in_keys))["psi"]
    torch.testing.assert_close(s, ref_s)
    torch.testing.assert_close(s2, ref_s2)
    assert not s.requires_grad


# ---------------------------------------------------------------- target networks
@pytest.mark.parametrize("updater_cls", [SoftUpdate, FusedSoftUpdate])
def test_target_unchanged_by_optimizer_and_moved_by_soft_update(updater_cls):
    loss, _ = make_loss()
    tau = 0.1
    updater = updater_cls(loss, tau=tau)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    names = ("actor_network", "qvalue_network")
    before = {n: getattr(loss, f"target_{n}_params").clone() for n in names}
    out = loss(make_data())
    (out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]).backward()
    opt.step()
    for n in names:
        after = getattr(loss, f"target_{n}_params")
        assert (after == before[n]).all(), n
        online = getattr(loss, f"{n}_params")
        assert not (online.data == before[n]).all(), n  # the online network did move
    updater.step()
    for n in names:
        online = getattr(loss, f"{n}_params").data
        expected = before[n] * (1 - tau) + online * tau
        got = getattr(loss, f"target_{n}_params")
        for key, value in expected.items(True, True):
            torch.testing.assert_close(got.get(key), value)
    assert not hasattr(loss, "_modules") or "target_vae_network_params" not in loss._modules


def test_no_target_updater_warns():
    loss, _ = make_loss(updater=False)
    with pytest.raises(UserWarning, match="updater"):
        loss(make_data())


# ---------------------------------------------------------------- keys, reduction, state dict
def test_set_keys_renaming_gives_the_same_losses_as_the_default_keys():
    """Every renamed key is read where the default one was: same losses, same priorities."""
    td = make_data()
    ref_loss, _ = make_loss()
    torch.manual_seed(2)
    ref = ref_loss(td.clone())
    ref_prio = td.clone()
    torch.manual_seed(2)
    ref_loss(ref_prio)

    loss, _ = make_loss()
    loss.set_keys(state="obs", action="act", reward="rew", terminated="term", priority="prio")
    renamed = td.clone()
    renamed.rename_key_("psi", "obs")
    renamed.rename_key_(("next", "psi"), ("next", "obs"))
    renamed.rename_key_("action", "act")
    renamed.rename_key_(("next", "reward"), ("next", "rew"))
    renamed.rename_key_(("next", "terminated"), ("next", "term"))
    torch.manual_seed(2)
    out = loss(renamed)
    for key in ref.keys():
        torch.testing.assert_close(out[key], ref[key], rtol=0, atol=0, msg=key)
    torch.testing.assert_close(renamed["prio"], ref_prio["td_error"], rtol=0, atol=0)
    assert "td_error" not in renamed.keys()
    assert set(loss.in_keys) == {"obs", ("next", "obs"), "act", ("next", "rew"), ("next", "term")}
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(nonsense="x")


def test_missing_key_error_names_the_key():
    loss, _ = make_loss()
    SoftUpdate(loss, tau=0.005)
    td = make_data()
    del td["next", "terminated"]
    with pytest.raises(KeyError, match="terminated"):
        loss(td)


@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_reduction_matches_none(reduction):
    td = make_data()
    loss_none, _ = make_loss(reduction="none")
    SoftUpdate(loss_none, tau=0.005)
    loss_red, _ = make_loss(reduction=reduction)
    SoftUpdate(loss_red, tau=0.005)
    torch.manual_seed(1)
    out_none = loss_none(td.clone())
    torch.manual_seed(1)
    out_red = loss_red(td.clone())
    for key in ("loss_vae", "loss_qvalue", "loss_actor"):
        assert out_none[key].shape == (B,)
        ref = out_none[key].mean() if reduction == "mean" else out_none[key].sum()
        torch.testing.assert_close(out_red[key], ref)


def test_prioritized_weights_scale_the_per_sample_losses():
    loss, _ = make_loss()
    SoftUpdate(loss, tau=0.005)
    td = make_data()
    w = torch.linspace(0.1, 2.0, B)
    loss_none, _ = make_loss(reduction="none")
    SoftUpdate(loss_none, tau=0.005)
    torch.manual_seed(3)
    per = loss_none(td.clone())
    td_w = td.clone()
    td_w["priority_weight"] = w
    torch.manual_seed(3)
    weighted = loss(td_w)
    for key in ("loss_vae", "loss_qvalue", "loss_actor"):
        # TorchRL's weighted mean: sum(w * l) / sum(w)
        torch.testing.assert_close(weighted[key], (per[key] * w).sum() / w.sum())


def test_state_dict_round_trip():
    loss, _ = make_loss()
    updater = SoftUpdate(loss, tau=0.3)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    out = loss(make_data())
    (out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]).backward()
    opt.step()
    updater.step()
    loss.make_value_estimator(gamma=0.7)
    state = loss.state_dict()
    torch.manual_seed(123)
    other, _ = make_loss()
    SoftUpdate(other, tau=0.3)
    other.load_state_dict(state)
    assert float(other.gamma) == pytest.approx(0.7)
    td = make_data(seed=5)
    torch.manual_seed(9)
    a = loss(td.clone())
    torch.manual_seed(9)
    b = other(td.clone())
    for key in a.keys():
        torch.testing.assert_close(a[key], b[key])


# ---------------------------------------------------------------- analytic checks
class StubVAE(nn.Module):
    """decode(s) = [s0, s1] + offset_j, j = the sample index (rows are grouped per transition)."""

    def __init__(self, n):
        super().__init__()
        self.n = n
        self.register_buffer("offsets", torch.linspace(-0.3, 0.3, n))
        self.lin = nn.Linear(1, 1)  # a parameter, so the loss has something to register

    def decode(self, state):
        j = torch.arange(state.shape[0]) % self.n
        return state[:, :2] + self.offsets[j, None]

    def forward(self, state, action):
        z = torch.zeros(*state.shape[:-1], 2)
        return self.decode(state), z, z


class LinearTwin(nn.Module):
    """Q_k(s, a) = c_k . a + d_k . s (fixed)."""

    def __init__(self):
        super().__init__()
        self.c = nn.Parameter(torch.tensor([[1.0, -2.0], [-1.5, 0.5]]))
        self.d = nn.Parameter(torch.tensor([[0.2, 0.0, -0.1], [0.0, 0.3, 0.1]]))

    def forward(self, state, action):
        return (action @ self.c.T + state @ self.d.T).T.unsqueeze(-1)


def test_critic_target_matches_hand_computation():
    torch.manual_seed(0)
    n, lmbda, gamma = 4, 0.75, 0.9
    actor = BCQPerturbation(S, [-10.0, -10.0], [10.0, 10.0], action_flexibility=0.0, hidden=4)  # xi = identity in the box
    loss = BCQLoss(actor, LinearTwin(), StubVAE(n), num_action_samples=n, lmbda=lmbda, reduction="none")
    loss.make_value_estimator(gamma=gamma)
    SoftUpdate(loss, tau=0.005)
    td = make_data()
    s, a, s2 = td["psi"], td["action"], td["next", "psi"]
    c = [[1.0, -2.0], [-1.5, 0.5]]
    d = [[0.2, 0.0, -0.1], [0.0, 0.3, 0.1]]

    def q_hand(k, state, action):
        return sum(c[k][m] * float(action[m]) for m in range(2)) + sum(d[k][m] * float(state[m]) for m in range(3))

    offsets = torch.linspace(-0.3, 0.3, n).tolist()
    value = loss.next_state_value(s2)
    per_sample = loss.qvalue_loss(td, state=s, next_state=s2)[0].detach()
    for i in range(B):
        mixes = []
        for j in range(n):
            a2 = [float(s2[i, 0]) + offsets[j], float(s2[i, 1]) + offsets[j]]
            q = [q_hand(k, s2[i], a2) for k in range(2)]
            mixes.append(lmbda * min(q) + (1 - lmbda) * max(q))
        assert float(value[i]) == pytest.approx(max(mixes), abs=1e-5)
        y = float(td["next", "reward"][i]) + (0.0 if bool(td["next", "terminated"][i]) else gamma * max(mixes))
        expected = sum((q_hand(k, s[i], a[i]) - y) ** 2 for k in range(2))
        assert float(per_sample[i]) == pytest.approx(expected, rel=1e-5, abs=1e-5)


def test_lmbda_one_is_clipped_double_q_and_zero_is_max():
    torch.manual_seed(0)
    actor = BCQPerturbation(S, [-10.0, -10.0], [10.0, 10.0], action_flexibility=0.0, hidden=4)
    s2 = make_data()["next", "psi"]
    values = {}
    for lmbda in (0.0, 1.0):
        loss = BCQLoss(actor, LinearTwin(), StubVAE(1), num_action_samples=1, lmbda=lmbda)
        SoftUpdate(loss, tau=0.005)
        values[lmbda] = loss.next_state_value(s2)
    q = LinearTwin()(s2, s2[:, :2] + StubVAE(1).offsets[0]).squeeze(-1).detach()
    torch.testing.assert_close(values[1.0], q.min(0).values)
    torch.testing.assert_close(values[0.0], q.max(0).values)


class StubPerturbation(nn.Module):
    """xi(s, a) = a + 0.1 * tanh(s @ W), W fixed (3 x 2)."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.tensor([[0.5, -1.0], [2.0, 0.3], [-0.7, 1.5]]))

    def forward(self, state, action):
        return action + 0.1 * torch.tanh(state @ self.w)


def test_actor_loss_matches_hand_computation():
    """loss_actor = -mean_i Q1(s_i, xi(s_i, D(s_i, z_i))), computed with python floats."""
    n = 3
    loss = BCQLoss(StubPerturbation(), LinearTwin(), StubVAE(n), num_action_samples=n)
    SoftUpdate(loss, tau=0.005)
    td = make_data()
    s = td["psi"]
    w = [[0.5, -1.0], [2.0, 0.3], [-0.7, 1.5]]
    c1, d1 = [1.0, -2.0], [0.2, 0.0, -0.1]  # Q1 of LinearTwin
    offsets = torch.linspace(-0.3, 0.3, n).tolist()
    q1s = []
    for i in range(B):
        si = [float(v) for v in s[i]]
        decoded = [si[0] + offsets[i % n], si[1] + offsets[i % n]]  # StubVAE.decode on B rows
        xi = [decoded[k] + 0.1 * math.tanh(sum(si[m] * w[m][k] for m in range(3))) for k in range(2)]
        q1s.append(sum(c1[k] * xi[k] for k in range(2)) + sum(d1[m] * si[m] for m in range(3)))
    expected = -sum(q1s) / B
    value, meta = loss.actor_loss(td)
    assert float(value.detach()) == pytest.approx(expected, rel=1e-5)
    assert float(meta["state_action_value_actor"]) == pytest.approx(-expected, rel=1e-5)
    assert float(loss(td)["loss_actor"].detach()) == pytest.approx(expected, rel=1e-5)
    # its gradient moves xi's weights to raise Q1: d(-Q1)/dW[m, k] = -mean_i c1[k] * 0.1 * (1 - tanh^2) * s_im
    value.backward()
    grad = loss.actor_network_params["w"].grad
    for m in range(3):
        for k in range(2):
            g = 0.0
            for i in range(B):
                si = [float(v) for v in s[i]]
                t = math.tanh(sum(si[j] * w[j][k] for j in range(3)))
                g -= c1[k] * 0.1 * (1 - t * t) * si[m] / B
            assert float(grad[m, k]) == pytest.approx(g, rel=1e-4, abs=1e-7)


class FixedPosteriorVAE(nn.Module):
    def __init__(self, recon, mean, log_std):
        super().__init__()
        self.lin = nn.Linear(1, 1)
        self.register_buffer("r", recon)
        self.register_buffer("m", mean)
        self.register_buffer("ls", log_std)

    def decode(self, state):
        return self.r[: state.shape[0]].clone() if state.shape[0] <= self.r.shape[0] else torch.zeros(state.shape[0], A)

    def forward(self, state, action):
        return self.r + 0 * self.lin.weight.sum(), self.m, self.ls


def test_vae_loss_is_mse_plus_weighted_closed_form_kl():
    g = torch.Generator().manual_seed(0)
    recon = torch.randn(B, A, generator=g)
    mean = torch.randn(B, 3, generator=g)
    log_std = torch.randn(B, 3, generator=g)
    actor = BCQPerturbation(S, LOW, HIGH, hidden=4)
    loss = BCQLoss(actor, BCQTwinCritic(S, A, hidden=4), FixedPosteriorVAE(recon, mean, log_std), kl_weight=0.5)
    SoftUpdate(loss, tau=0.005)
    td = make_data()
    value, meta = loss.vae_loss(td, state=td["psi"])
    kl = torch.distributions.kl_divergence(
        torch.distributions.Normal(mean, log_std.exp()), torch.distributions.Normal(0.0, 1.0)
    ).mean(-1)
    mse = (recon - td["action"]).pow(2).mean(-1)
    torch.testing.assert_close(meta["kl"], kl.mean())
    torch.testing.assert_close(meta["recon"], mse.mean())
    torch.testing.assert_close(value, (mse + 0.5 * kl).mean())


# ---------------------------------------------------------------- networks
def test_vae_log_std_clamp_and_latent_clip_and_box():
    torch.manual_seed(0)
    vae = BCQVAE(S, LOW, HIGH, latent_dim=2, hidden=8)
    with torch.no_grad():
        vae.encoder[-1].bias[2:] = 100.0  # log-std pre-activation far above 15
    _, log_std = vae.encode(torch.randn(4, S), torch.zeros(4, A))
    assert torch.allclose(log_std, torch.full_like(log_std, 15.0))
    with torch.no_grad():
        vae.encoder[-1].bias[2:] = -100.0
    assert torch.allclose(vae.encode(torch.randn(4, S), torch.zeros(4, A))[1], torch.full((4, 2), -4.0))
    z = vae.sample_prior((20000,))
    assert z.abs().max() <= 0.5
    # P(|N(0,1)| > 0.5) = 0.617: that fraction sits on the clip bounds
    assert (z.abs() == 0.5).float().mean().item() == pytest.approx(0.617, abs=0.01)
    with torch.no_grad():
        vae.decoder[-1].bias[:] = torch.tensor([50.0, -50.0])
    a = vae.decode(torch.randn(100, S))
    torch.testing.assert_close(a, torch.stack([HIGH[0], LOW[1]]).expand(100, 2))


def test_perturbation_is_bounded_by_action_flexibility_half_range_and_stays_in_box():
    torch.manual_seed(0)
    actor = BCQPerturbation(S, LOW, HIGH, action_flexibility=0.05, hidden=8)
    with torch.no_grad():
        actor.net[-1].bias[:] = torch.tensor([30.0, -30.0])  # saturate tanh
    a = LOW + (HIGH - LOW) * torch.rand(500, A)
    out = actor(torch.randn(500, S), a)
    bound = 0.05 * (HIGH - LOW) / 2
    assert ((out - a).abs() <= bound + 1e-6).all()
    assert ((out >= LOW) & (out <= HIGH)).all()
    inside = (a[:, 0] < HIGH[0] - bound[0]) & (a[:, 1] > LOW[1] + bound[1])
    torch.testing.assert_close((out - a)[inside], bound.mul(torch.tensor([1.0, -1.0])).expand(int(inside.sum()), 2))


def test_twin_critic_members_are_independent():
    torch.manual_seed(0)
    q = BCQTwinCritic(S, A, hidden=8)
    s, a = torch.randn(5, S), torch.randn(5, A)
    out = q(s, a)
    assert out.shape == (2, 5, 1)
    torch.testing.assert_close(out[0], q.members[0](torch.cat([s, a], -1)))
    torch.testing.assert_close(out[1], q.members[1](torch.cat([s, a], -1)))
    torch.testing.assert_close(q.q1(s, a), out[0])
    assert not torch.allclose(out[0], out[1])


def test_bad_inputs_raise_clear_errors():
    nets = make_bcq_networks(S, LOW, HIGH, hidden=8)
    with pytest.raises(ValueError, match="action_high > action_low"):
        BCQVAE(S, [0.0, 1.0], [0.0, 2.0])
    with pytest.raises(ValueError, match="differ from the actor_network box"):
        BCQLoss(nets.actor, nets.qvalue, nets.vae, bounds=([-1.0, 0.0], [1.0, 1.0]))
    with pytest.raises(ValueError, match="num_action_samples"):
        BCQLoss(nets.actor, nets.qvalue, nets.vae, num_action_samples=0)
    with pytest.raises(ValueError, match="extractor_losses"):
        BCQLoss(nets.actor, nets.qvalue, nets.vae, extractor_losses=("critic",))
    with pytest.raises(TypeError, match="decode"):
        BCQLoss(nets.actor, nets.qvalue, nets.qvalue)
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae)
    with pytest.raises(NotImplementedError, match="TD0"):
        from torchrl.objectives.utils import ValueEstimators

        loss.make_value_estimator(ValueEstimators.GAE)


@pytest.mark.parametrize("scope", ["target", "all"])
def test_autocast_bf16_is_close_to_float32(scope):
    loss32, _ = make_loss()
    SoftUpdate(loss32, tau=0.005)
    loss16, _ = make_loss(autocast_dtype=torch.bfloat16, autocast_scope=scope)
    SoftUpdate(loss16, tau=0.005)
    td = make_data()
    torch.manual_seed(4)
    a = loss32(td.clone())
    torch.manual_seed(4)
    b = loss16(td.clone())
    for key in ("loss_vae", "loss_qvalue", "loss_actor"):
        assert b[key].dtype == torch.float32
        torch.testing.assert_close(b[key], a[key], rtol=0.05, atol=0.02)


# ---------------------------------------------------------------- policy
def test_policy_picks_the_q1_argmax_among_candidates():
    torch.manual_seed(0)
    n = 7
    vae = StubVAE(n)
    actor = BCQPerturbation(S, [-10.0, -10.0], [10.0, 10.0], action_flexibility=0.0, hidden=4)
    critic = LinearTwin()
    policy = BCQPolicy(actor, critic, vae, num_samples=n)
    td = TensorDict({"psi": torch.randn(6, S)}, [6])
    out = policy(td)["action"]
    # Q1 = a0 - 2 a1 + const: increasing in the common offset with slope -1, so the lowest offset wins
    expected = td["psi"][:, :2] + vae.offsets[0]
    torch.testing.assert_close(out, expected)


def test_policy_drives_a_torchrl_rollout():
    from torchrl.envs import GymEnv

    env = GymEnv("Pendulum-v1")
    env.set_seed(0)
    torch.manual_seed(0)
    nets = make_bcq_networks(3, [-2.0], [2.0], hidden=16, latent_dim=2)
    policy = BCQPolicy(nets.actor, nets.qvalue, nets.vae, state_key="observation", num_samples=4)
    rollout = env.rollout(12, policy)
    assert rollout.batch_size == (12,)
    assert rollout["action"].shape == (12, 1)
    assert (rollout["action"].abs() <= 2.0).all()
    env.close()


def test_policy_with_extractor_writes_state_and_action():
    extractor = make_extractor()
    torch.manual_seed(0)
    nets = make_bcq_networks(8, LOW, HIGH, hidden=8, latent_dim=2)
    policy = BCQPolicy(nets.actor, nets.qvalue, nets.vae, feature_extractor=extractor)
    assert policy.in_keys == ["pixels", "speed", "last_action"]
    td = make_data(image=True).exclude("next", "action")
    out = policy(td)
    assert out["psi"].shape == (B, 8)
    a = out["action"]
    assert a.shape == (B, A) and ((a >= LOW) & (a <= HIGH)).all()


def test_target_value_follows_soft_updates_and_loaded_state():
    """The target networks used in the critic target are the (soft-updated, loaded) target parameters."""
    loss, nets = make_loss()
    updater = SoftUpdate(loss, tau=0.5)
    opt = torch.optim.Adam(loss.parameters(), lr=0.05)
    s2 = make_data()["next", "psi"]

    def reference(l):
        torch.manual_seed(7)
        rep = s2.repeat_interleave(N, 0)
        dec = l.vae_network.decode(rep)
        with torch.no_grad():
            with l.target_actor_network_params.to_module(l.actor_network):
                act = l.actor_network(rep, dec)
            with l.target_qvalue_network_params.to_module(l.qvalue_network):
                q = l.qvalue_network(rep, act).squeeze(-1)
        return (0.75 * q.min(0).values + 0.25 * q.max(0).values).view(-1, N).max(-1).values

    def ours(l):
        torch.manual_seed(7)
        return l.next_state_value(s2)

    loss(make_data())  # builds the cached target copies
    for _ in range(3):
        out = loss(make_data())
        opt.zero_grad()
        (out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]).backward()
        opt.step()
        updater.step()
    torch.testing.assert_close(ours(loss), reference(loss))
    other, _ = make_loss()
    other(make_data())
    other.load_state_dict(loss.state_dict())
    torch.testing.assert_close(ours(other), reference(loss))


@pytest.mark.parametrize("state_dim", [S, 40])  # repeat path and split-first-layer path
def test_repeated_forwards_equal_repeat_then_forward(state_dim):
    """The *_repeated paths equal the plain forward on repeat_interleave'd states."""
    torch.manual_seed(0)
    nets = make_bcq_networks(state_dim, LOW, HIGH, hidden=16, latent_dim=2)
    n, s = 6, torch.randn(4, state_dim)
    rep = s.repeat_interleave(n, 0)
    torch.manual_seed(1)
    dec_rep = nets.vae.decode_repeated(s, n)
    torch.manual_seed(1)
    torch.testing.assert_close(dec_rep, nets.vae.decode(rep))
    a = LOW + (HIGH - LOW) * torch.rand(4 * n, A)
    torch.testing.assert_close(nets.actor.forward_repeated(s, a, n), nets.actor(rep, a))
    torch.testing.assert_close(nets.qvalue.forward_repeated(s, a, n), nets.qvalue(rep, a))
    torch.testing.assert_close(nets.qvalue.q1_repeated(s, a, n), nets.qvalue.q1(rep, a))


def test_latents_are_sampled_under_torchrl_deterministic_mode():
    """TorchRL runs *_loss under deterministic exploration: the VAE must still draw z."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    loss, _ = make_loss()
    td = make_data()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.manual_seed(0)
        a = loss.vae_loss(td)[1]["recon"]
        torch.manual_seed(1)
        b = loss.vae_loss(td)[1]["recon"]
        torch.manual_seed(0)
        c = loss.vae_loss(td)[1]["recon"]
    assert a != b and a == c


def test_e2e_with_the_fig10_image_encoder():
    """Integration with gvfrl.modules.ImageStateEncoder on 1x60x120 Jackal images."""
    from gvfrl.modules import LIGHT_CHANNELS, ImageStateEncoder

    enc = ImageStateEncoder(60, 120, channels=LIGHT_CHANNELS)
    extractor = TensorDictModule(enc, in_keys=["pixels", "speed", "last_action"], out_keys=["psi"])
    torch.manual_seed(0)
    nets = make_bcq_networks(enc.out_features, LOW, HIGH, hidden=16, latent_dim=2)
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, feature_extractor=extractor, num_action_samples=3)
    SoftUpdate(loss, tau=0.005)
    g = torch.Generator().manual_seed(0)

    def obs(b):
        return {"pixels": torch.randint(0, 256, (b, 1, 60, 120), dtype=torch.uint8, generator=g),
                "speed": torch.rand(b, 1, generator=g), "last_action": LOW + (HIGH - LOW) * torch.rand(b, 2, generator=g)}

    td = TensorDict({**obs(4), "action": LOW + (HIGH - LOW) * torch.rand(4, 2, generator=g),
                     "next": {**obs(4), "reward": torch.randn(4, 1, generator=g),
                              "done": torch.zeros(4, 1, dtype=torch.bool),
                              "terminated": torch.zeros(4, 1, dtype=torch.bool)}}, [4])
    assert _grad_owners(loss, "loss_qvalue", td) == {"qvalue_network", "feature_extractor"}
    assert _grad_owners(loss, "loss_actor", td) == {"actor_network"}
    policy = BCQPolicy(nets.actor, nets.qvalue, nets.vae, feature_extractor=extractor)
    action = policy(td.exclude("next", "action", "psi"))["action"]
    assert action.shape == (4, 2) and ((action >= LOW) & (action <= HIGH)).all()


def test_fused_soft_update_equals_soft_update_over_steps_and_after_reload():
    """FusedSoftUpdate moves every target exactly as SoftUpdate, also after load_state_dict."""
    (a, _), (b, _) = make_loss(updater=False), make_loss(updater=False)
    ua, ub = SoftUpdate(a, tau=0.2), FusedSoftUpdate(b, tau=0.2)
    for step in range(3):
        with torch.no_grad():
            for la, lb in zip(a.parameters(), b.parameters()):
                noise = torch.randn_like(la)
                la.add_(noise)
                lb.add_(noise)
        ua.step()
        ub.step()
        if step == 1:  # a fresh copy of the state into b: storages may change
            b.load_state_dict(a.state_dict())
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        torch.testing.assert_close(sb[k], sa[k], rtol=0, atol=1e-6, msg=k)


def test_fused_soft_update_follows_replaced_parameter_storage():
    """``p.data = ...`` between steps: the update reads the new storage, as SoftUpdate does."""
    (a, _), (b, _) = make_loss(updater=False), make_loss(updater=False)
    ua, ub = SoftUpdate(a, tau=0.3), FusedSoftUpdate(b, tau=0.3)
    ua.step()
    ub.step()
    for la, lb in zip(a.actor_network_params.values(True, True), b.actor_network_params.values(True, True)):
        fresh = la.data.clone() + 1.0
        la.data = fresh
        lb.data = fresh.clone()
    ua.step()
    ub.step()
    for key, value in a.target_actor_network_params.items(True, True):
        torch.testing.assert_close(b.target_actor_network_params.get(key), value, rtol=0, atol=1e-6)
