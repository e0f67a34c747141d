"""BCQ from a TorchRL project: one place for keys and box, TensorDictModules, specs, determinism, renames."""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SoftUpdate

from gvfrl.agents import (
    JACKAL_ACTION_BOX,
    BCQPerturbation,
    BCQPolicy,
    BCQVAE,
    make_bcq_networks,
)
from gvfrl.objectives import BCQLoss

pytestmark = pytest.mark.filterwarnings("error")

S, A, B = 3, 2, 8
LOW = torch.tensor([-2.0, 0.1])
HIGH = torch.tensor([2.0, 0.6])


def nets_(state_dim=S, low=LOW, high=HIGH, seed=0, **kwargs):
    torch.manual_seed(seed)
    return make_bcq_networks(state_dim, low, high, hidden=16, latent_dim=2, **kwargs)


def data(batch=B, state_key="observation", action_key="action", seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            state_key: torch.randn(batch, S, generator=g),
            action_key: LOW + (HIGH - LOW) * torch.rand(batch, A, generator=g),
            "next": {
                state_key: torch.randn(batch, S, generator=g),
                "reward": torch.randn(batch, 1, generator=g),
                "done": torch.zeros(batch, 1, dtype=torch.bool),
                "terminated": torch.rand(batch, 1, generator=g) < 0.3,
            },
        },
        [batch],
    )


# ---------------------------------------------------------------- rename phi -> action_flexibility
def test_old_phi_keyword_raises_naming_action_flexibility():
    with pytest.raises(TypeError, match="action_flexibility"):
        make_bcq_networks(S, LOW, HIGH, phi=0.1)
    with pytest.raises(TypeError, match="action_flexibility"):
        BCQPerturbation(S, LOW, HIGH, phi=0.1)
    with pytest.raises(TypeError, match="unexpected keyword.*'hiden'"):
        make_bcq_networks(S, LOW, HIGH, hiden=8)
    nets = nets_(action_flexibility=0.2)
    assert nets.actor.action_flexibility == 0.2
    torch.testing.assert_close(nets.actor.max_perturbation, 0.2 * (HIGH - LOW) / 2)


# ---------------------------------------------------------------- the action box
def test_make_bcq_networks_needs_a_box_and_reads_specs():
    with pytest.raises(ValueError, match="JACKAL_ACTION_BOX"):
        make_bcq_networks(S)
    with pytest.raises(ValueError, match="action_high"):
        make_bcq_networks(S, LOW)
    jackal = make_bcq_networks(11, *JACKAL_ACTION_BOX, hidden=8)
    torch.testing.assert_close(jackal.box.low, torch.tensor([-math.pi / 2, 0.1]))
    torch.testing.assert_close(jackal.box.high, torch.tensor([math.pi / 2, 0.6]))

    from torchrl.data import Bounded, Unbounded

    spec = Bounded(torch.tensor([-3.0, 0.0]), torch.tensor([1.0, 0.5]), shape=(2,))
    from_spec = make_bcq_networks(S, action_spec=spec, hidden=8)
    for net in (from_spec.actor, from_spec.vae):
        torch.testing.assert_close(net.box.low, torch.tensor([-3.0, 0.0]))
        torch.testing.assert_close(net.box.high, torch.tensor([1.0, 0.5]))
    with pytest.raises(ValueError, match="not both"):
        make_bcq_networks(S, LOW, HIGH, action_spec=spec)
    with pytest.raises(TypeError, match="Bounded"):
        make_bcq_networks(S, action_spec=Unbounded(shape=(2,)))
    # and back: the box as a spec
    out = jackal.box.spec()
    assert out.shape == (2,)
    torch.testing.assert_close(out.space.low, jackal.box.low)
    torch.testing.assert_close(out.space.high, jackal.box.high)


def test_loss_box_is_the_networks_and_must_agree():
    nets = nets_()
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae)
    assert loss.action_box is nets.actor.box
    other = nets_(low=[-1.0, 0.1], high=[1.0, 0.6])
    with pytest.raises(ValueError, match="actor_network box .* differs from the vae_network box"):
        BCQLoss(nets.actor, nets.qvalue, other.vae)


# ---------------------------------------------------------------- VAE action normalisation
def test_vae_normalises_actions_for_the_encoder_and_the_error():
    torch.manual_seed(0)
    normed = BCQVAE(S, LOW, HIGH, latent_dim=2, hidden=8)  # normalize_actions=True by default
    raw = BCQVAE(S, LOW, HIGH, latent_dim=2, hidden=8, normalize_actions=False)
    raw.load_state_dict(normed.state_dict())  # the flag is not in the state dict
    s = torch.randn(5, S)
    a = LOW + (HIGH - LOW) * torch.rand(5, A)
    unit = (a - (HIGH + LOW) / 2) / ((HIGH - LOW) / 2)
    assert unit.abs().max() <= 1.0
    for got, ref in zip(normed.encode(s, a), raw.encode(s, unit)):
        torch.testing.assert_close(got, ref)
    z = torch.randn(5, 2)
    torch.testing.assert_close(normed.decode(s, z), raw.decode(s, z))  # same decoder map either way
    r = LOW + (HIGH - LOW) * torch.rand(5, A)
    half = (HIGH - LOW) / 2
    torch.testing.assert_close(normed.reconstruction_error(r, a), (((r - a) / half) ** 2).mean(-1))
    torch.testing.assert_close(raw.reconstruction_error(r, a), ((r - a) ** 2).mean(-1))


def test_kl_weight_scaling_rule_between_raw_and_normalised_units():
    """Cube box of half range h: raw loss with kl_weight w h^2 equals h^2 times the normalised loss with w."""
    h, w = 3.0, 0.5
    low, high = torch.full((A,), -h), torch.full((A,), h)
    losses = {}
    for normalize, kl_weight in ((True, w), (False, w * h * h)):
        nets = nets_(low=low, high=high, normalize_actions=normalize)
        loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, kl_weight=kl_weight)
        td = data(state_key="psi")
        td["action"] = low + (high - low) * torch.rand(B, A, generator=torch.Generator().manual_seed(1))
        if not normalize:  # raw encoder input = h * normalised input: scale the first layer to match
            with torch.no_grad():
                nets.vae.encoder[0].weight[:, S:] /= h
        torch.manual_seed(3)
        losses[normalize] = loss.vae_loss(td)[0].detach()
    torch.testing.assert_close(losses[False], h * h * losses[True])


# ---------------------------------------------------------------- TensorDictModules and keys
def test_tensordict_modules_read_and_write_their_keys():
    nets = nets_()
    mods = nets.tensordict_modules(state_key="obs", action_key="act")
    td = data(state_key="obs", action_key="act")
    s, a = td["obs"], td["act"]
    torch.testing.assert_close(mods.actor(td.clone())["perturbed_action"], nets.actor(s, a))
    q = mods.qvalue(td.clone())["state_action_value"]
    assert q.shape == (B, 2)
    torch.testing.assert_close(q, nets.qvalue(s, a).squeeze(-1).T)
    torch.manual_seed(4)
    out = mods.vae(td.clone())
    torch.manual_seed(4)
    recon, mean, log_std = nets.vae(s, a)
    for key, ref in (("reconstruction", recon), ("mean", mean), ("log_std", log_std)):
        torch.testing.assert_close(out["vae", key], ref)
    assert set(p.data_ptr() for p in mods.qvalue.parameters()) == set(p.data_ptr() for p in nets.qvalue.parameters())
    policy = BCQPolicy(mods.actor, mods.qvalue, mods.vae, state_key="obs", action_key="act")
    assert (policy.actor, policy.qvalue, policy.vae) == (nets.actor, nets.qvalue, nets.vae)


def test_loss_takes_its_keys_from_tensordict_modules():
    nets = nets_()
    mods = nets.tensordict_modules(state_key="obs", action_key="act")
    from_mods = BCQLoss(mods.actor, mods.qvalue, mods.vae)
    assert from_mods.tensor_keys.state == "obs" and from_mods.tensor_keys.action == "act"
    SoftUpdate(from_mods, tau=0.005)
    explicit_nets = nets_()
    explicit = BCQLoss(explicit_nets.actor, explicit_nets.qvalue, explicit_nets.vae)
    explicit.set_keys(state="obs", action="act")
    SoftUpdate(explicit, tau=0.005)
    td = data(state_key="obs", action_key="act")
    torch.manual_seed(5)
    a = from_mods(td.clone())
    torch.manual_seed(5)
    b = explicit(td.clone())
    for key in a.keys():
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    other = nets.tensordict_modules(state_key="psi", action_key="act")
    with pytest.raises(ValueError, match="in_keys disagree"):
        BCQLoss(mods.actor, other.qvalue, mods.vae)


def test_extractor_out_key_becomes_the_state_key():
    enc = TensorDictModule(nn.Linear(4, S), in_keys=["pixels"], out_keys=["features"])
    nets = nets_()
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, feature_extractor=enc)
    assert loss.tensor_keys.state == "features"
    policy = loss.policy()
    assert policy.in_keys == ["pixels"] and policy.state_key == "features"
    mods = nets.tensordict_modules(state_key="obs")
    with pytest.raises(ValueError, match="writes 'features' but the networks read"):
        BCQLoss(mods.actor, mods.qvalue, mods.vae, feature_extractor=enc)


# ---------------------------------------------------------------- the policy from the loss
def test_policy_from_loss_uses_its_keys_box_and_live_parameters():
    nets = nets_()
    loss = BCQLoss(nets.actor, nets.qvalue, nets.vae, num_action_samples=6)
    loss.set_keys(state="obs", action="act")
    SoftUpdate(loss, tau=0.005)
    policy = loss.policy()
    assert isinstance(policy, BCQPolicy)
    assert policy.in_keys == ["obs"] and policy.out_keys == ["act"] and policy.num_samples == 6
    spec = policy.spec["act"]
    torch.testing.assert_close(spec.space.low, LOW)
    torch.testing.assert_close(spec.space.high, HIGH)
    td = data(state_key="obs", action_key="act")
    obs = td.select("obs")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        before = policy(obs.clone())["act"]
        ref = BCQPolicy(nets.actor, nets.qvalue, nets.vae, num_samples=6, state_key="obs", action_key="act")
        torch.testing.assert_close(before, ref(obs.clone())["act"], rtol=0, atol=0)
        opt = torch.optim.Adam(loss.parameters(), lr=0.05)
        for _ in range(3):
            out = loss(td.clone())
            opt.zero_grad()
            (out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]).backward()
            opt.step()
        after = policy(obs.clone())["act"]  # built before training: follows it
        torch.testing.assert_close(after, loss.policy()(obs.clone())["act"], rtol=0, atol=0)
    assert not torch.equal(after, before)
    assert spec.is_in(after)


def test_policy_in_rollout_and_collector_stays_in_the_env_spec():
    import warnings

    from torchrl.envs import GymEnv

    with warnings.catch_warnings():  # torchrl 0.14's collector module warns about its own classes
        warnings.simplefilter("ignore", DeprecationWarning)
        from torchrl.collectors import Collector

    env = GymEnv("Pendulum-v1")
    env.set_seed(0)
    nets = make_bcq_networks(3, action_spec=env.action_spec, hidden=16, latent_dim=2)
    mods = nets.tensordict_modules(state_key="observation")
    loss = BCQLoss(mods.actor, mods.qvalue, mods.vae)
    policy = loss.policy(num_samples=4)
    torch.testing.assert_close(policy.spec["action"].space.low, env.action_spec.space.low)
    rollout = env.rollout(15, policy)
    assert rollout.batch_size == (15,) and env.action_spec.is_in(rollout["action"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        collector = Collector(env, policy, frames_per_batch=10, total_frames=20,
                              auto_register_policy_transforms=False)  # no recurrent state to track
        batches = [b for b in collector]
        collector.shutdown()
    assert [b.numel() for b in batches] == [10, 10]
    assert all(env.action_spec.is_in(b["action"]) for b in batches)
    env.close()


# ---------------------------------------------------------------- deterministic choice
def hand_choice(nets, state, n):
    """argmax_k Q1(s, xi(s, D(s, z_k))) over the VAE's fixed latents, one state at a time."""
    z = nets.vae.fixed_latents(n)
    out = []
    with torch.no_grad():
        for s in state:
            rep = s.expand(n, -1)
            cand = nets.actor(rep, nets.vae.decode(rep, z))
            out.append(cand[nets.qvalue.q1(rep, cand).squeeze(-1).argmax()])
    return torch.stack(out)


def test_fixed_latents_spread_over_the_clipped_prior():
    vae = nets_().vae
    z = vae.fixed_latents(16)
    assert z.shape == (16, 2)
    torch.testing.assert_close(z[0], torch.zeros(2))
    assert z.abs().max() <= vae.latent_clip
    assert len({tuple(row.tolist()) for row in z}) == 16
    torch.testing.assert_close(vae.fixed_latents(16), z, rtol=0, atol=0)
    with pytest.raises(ValueError, match="n must be >= 1"):
        vae.fixed_latents(0)


@pytest.mark.parametrize("state_dim", [S, 40])  # plain and split-first-layer paths
def test_deterministic_exploration_gives_the_fixed_latent_argmax(state_dim):
    nets = nets_(state_dim)
    policy = BCQPolicy(nets.actor, nets.qvalue, nets.vae, num_samples=7, state_key="obs")
    state = torch.randn(5, state_dim)
    td = TensorDict({"obs": state}, [5])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.manual_seed(0)
        a = policy(td.clone())["action"]
        torch.manual_seed(1)
        b = policy(td.clone())["action"]
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    torch.testing.assert_close(a, hand_choice(nets, state, 7))
    with set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(0)
        c = policy(td.clone())["action"]
        torch.manual_seed(1)
        d = policy(td.clone())["action"]
    assert not torch.equal(c, d)


def test_generator_makes_random_choices_reproducible():
    nets = nets_()
    td = TensorDict({"psi": torch.randn(6, S)}, [6])

    def act(seed, global_seed):
        policy = BCQPolicy(nets.actor, nets.qvalue, nets.vae, num_samples=5,
                           generator=torch.Generator().manual_seed(seed))
        torch.manual_seed(global_seed)
        return policy(td.clone())["action"]

    torch.testing.assert_close(act(5, 0), act(5, 1), rtol=0, atol=0)
    assert not torch.equal(act(5, 0), act(6, 0))
    with pytest.raises(TypeError, match="torch.Generator"):
        BCQPolicy(nets.actor, nets.qvalue, nets.vae, generator=5)
