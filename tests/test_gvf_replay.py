"""OfflineReplay, flip augmentation and OfflineFeeder on a synthetic memory-mapped dataset."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gvfrl.data import OfflineReplay, check_dataset, flip_
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.gvf.feeders import OfflineFeeder

N, H, W = 40, 6, 10


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(N, H, W, n_bags=4, seed=0, path=tmp_path_factory.mktemp("ds") / "data")


def test_dataset_is_memmapped_with_conventions_keys(dataset):
    assert dataset.is_memmap()
    assert set(dataset.keys()) == {"pixels", "alpha", "beta", "speed", "action", "last_action", "done", "bag_id", "road_id", "stamp"}
    check_dataset(dataset)


def test_gathered_next_state_is_row_t_plus_one(dataset):
    replay = OfflineReplay(dataset, 100, flip=False)
    rows = replay.transition_rows()
    assert not dataset["done"][rows].any() and (rows < N - 1).all()
    replay.extend(replay.virtual_index(rows), rho=torch.ones(rows.numel()))
    batch = replay.sample(64, "uniform")
    r = batch["vindex"] // 2
    assert torch.equal(batch["pixels"], dataset["pixels"][r])
    assert torch.equal(batch["action"], dataset["action"][r])
    assert torch.equal(batch["speed"], dataset["speed"][r].unsqueeze(-1))
    assert torch.equal(batch["next", "pixels"], dataset["pixels"][r + 1])
    assert torch.equal(batch["next", "last_action"], dataset["last_action"][r + 1])
    assert torch.equal(batch["next", "speed"], dataset["speed"][r + 1].unsqueeze(-1))
    cum = torch.stack([dataset["alpha"][r + 1], dataset["beta"][r + 1]], -1)
    assert torch.equal(batch["next", "cumulant"], cum)
    assert not batch["next", "terminated"].any()
    # inside a segment the next last_action is this action (dataset convention)
    assert torch.equal(batch["next", "last_action"], batch["action"])


def test_flip_negates_the_right_fields_and_mirrors_pixels(dataset):
    replay = OfflineReplay(dataset, 100, flip=True)
    rows = replay.transition_rows()[:10]
    plain = replay.gather(replay.virtual_index(rows, False))
    flipped = replay.gather(replay.virtual_index(rows, True))
    assert torch.equal(flipped["pixels"], plain["pixels"].flip(-1))
    assert torch.equal(flipped["next", "pixels"], plain["next", "pixels"].flip(-1))
    for key in ("action", "last_action"):
        assert torch.equal(flipped[key][:, 0], -plain[key][:, 0])
        assert torch.equal(flipped[key][:, 1], plain[key][:, 1])
    assert torch.equal(flipped["next", "last_action"][:, 0], -plain["next", "last_action"][:, 0])
    assert torch.equal(flipped["next", "cumulant"], -plain["next", "cumulant"])  # alpha and beta
    assert torch.equal(flipped["speed"], plain["speed"]) and torch.equal(flipped["next", "speed"], plain["next", "speed"])
    # a mixed batch flips only the odd virtual indices
    mixed = replay.gather(torch.stack([replay.virtual_index(rows[:1], False), replay.virtual_index(rows[:1], True)]).reshape(-1))
    assert torch.equal(mixed["pixels"][0], plain["pixels"][0]) and torch.equal(mixed["pixels"][1], flipped["pixels"][0])


def test_flip_on_dataset_layout_is_an_involution(dataset):
    rows = dataset[:5].to_tensordict()
    twice = flip_(flip_(rows.clone()))
    assert (twice == rows).all()
    once = flip_(rows.clone())
    assert torch.equal(once["alpha"], -rows["alpha"]) and torch.equal(once["beta"], -rows["beta"])
    assert torch.equal(once["speed"], rows["speed"]) and torch.equal(once["bag_id"], rows["bag_id"])


def test_fifo_drops_the_oldest(dataset):
    replay = OfflineReplay(dataset, 10, flip=False)
    vindex = replay.virtual_index(replay.transition_rows()[:15])
    for chunk in vindex.split(4):
        replay.extend(chunk, rho=torch.ones(chunk.numel()))
    assert len(replay) == 10
    assert set(replay.stored()["vindex"].tolist()) == set(vindex[5:].tolist())
    seen = torch.cat([replay.sample(50, "rho")["vindex"] for _ in range(10)])
    assert set(seen.tolist()) <= set(vindex[5:].tolist())


def test_rho_proportional_sampling_over_indices(dataset):
    replay = OfflineReplay(dataset, 100, flip=False, generator=torch.Generator().manual_seed(0))
    vindex = replay.virtual_index(replay.transition_rows()[:4])
    rho = torch.tensor([1.0, 2.0, 3.0, 4.0])
    replay.extend(vindex, rho=rho)
    assert replay.rho_bar == pytest.approx(2.5)
    draws = torch.cat([replay.sample(2000, "rho", with_next=False)["vindex"] for _ in range(10)])
    freq = torch.stack([(draws == v).double().mean() for v in vindex])
    np.testing.assert_allclose(freq.numpy(), (rho / rho.sum()).numpy(), atol=0.01)


def test_rejects_rows_without_successor(dataset):
    replay = OfflineReplay(dataset, 10, flip=False)
    last_of_bag = int(torch.nonzero(dataset["done"])[0])
    with pytest.raises(ValueError, match=f"row {last_of_bag} has done=True"):
        replay.extend(torch.tensor([2 * last_of_bag]), rho=torch.ones(1))
    with pytest.raises(ValueError, match="flip=False"):
        replay.extend(torch.tensor([1]), rho=torch.ones(1))
    with pytest.raises(ValueError, match="no ImportanceRatio"):
        replay.extend(torch.tensor([0]))


def test_check_dataset_names_the_field(dataset):
    bad = dataset[:10].to_tensordict()
    bad["speed"] = bad["speed"].double()
    with pytest.raises(ValueError, match="'speed' has dtype torch.float64"):
        check_dataset(bad)
    with pytest.raises(ValueError, match="'alpha' is missing"):
        check_dataset(dataset[:10].to_tensordict().exclude("alpha"))


def test_feeder_reads_bags_in_seeded_order(dataset):
    feeder = OfflineFeeder(dataset, seed=3, flip=True, chunk_size=7, cycle=False)
    chunks = []
    while (c := feeder.next_chunk()) is not None:
        chunks.append(c)
    order = torch.cat(chunks)
    assert torch.equal(order[1::2], order[0::2] + 1)  # each transition then its mirror
    rows = (order[0::2] // 2).numpy()
    bags = dataset["bag_id"].numpy()[rows]
    expected_bags = feeder.bag_order(0)
    assert [int(b) for b in dict.fromkeys(bags.tolist())] == expected_bags
    assert sorted(expected_bags) == [0, 1, 2, 3]
    for b in expected_bags:
        r = rows[bags == b]
        assert (np.diff(r) == 1).all()  # in time order, no gaps
    assert not dataset["done"].numpy()[rows].any()
    assert len(rows) == feeder.n_transitions == N - 4
    for b in expected_bags:  # bag_items counts what a pass yields of each bag, flip included
        assert feeder.bag_items(b) == 2 * int((bags == b).sum())
    assert OfflineFeeder(dataset, flip=False).bag_items(expected_bags[0]) == int((bags == expected_bags[0]).sum())


def test_feeder_state_round_trip_and_cycle(dataset):
    a = OfflineFeeder(dataset, seed=1, chunk_size=16)
    for _ in range(7):  # past the end of pass 0 (72 items)
        a.next_chunk()
    b = OfflineFeeder(dataset, seed=1, chunk_size=16)
    b.load_state_dict(a.state_dict())
    assert a.epoch == 1
    for _ in range(5):
        assert torch.equal(a.next_chunk(), b.next_chunk())


@pytest.mark.parametrize("width", [16, 120, 10])
@pytest.mark.parametrize("rows", [[0, 3, 4], [3, 4, 5], [], [2]])
def test_mirror_rows_block_and_scattered_paths(width, rows):
    from gvfrl.data.transitions import _mirror_rows_

    rng = np.random.default_rng(0)
    px = rng.integers(0, 256, (6, 2, 3, width), dtype=np.uint8)
    mask = np.isin(np.arange(6), rows)
    out = px.copy()
    _mirror_rows_(out, mask)
    expected = px.copy()
    expected[mask] = px[mask, ..., ::-1]
    assert np.array_equal(out, expected)


def test_proportional_draw_equals_torchrl_sampler(dataset):
    """The sampling fast path draws exactly the slots PrioritizedSampler.sample draws."""
    from gvfrl.data.replay import _draw_proportional

    replay = OfflineReplay(dataset, 100, flip=True)
    rows = replay.transition_rows()
    rho = torch.rand(rows.numel(), generator=torch.Generator().manual_seed(3)) + 0.05
    replay.extend(replay.virtual_index(rows), rho=rho)
    n = len(replay)
    for zero_rho in (False, True):
        if zero_rho:  # a stored rho = 0 takes the boundary-checking path
            from gvfrl.data.replay import _write_rho
            _write_rho(replay.buffer, torch.tensor([3, 4]), torch.zeros(2), "rho")
        state = replay.generator.get_state()
        ours, total = _draw_proportional(replay.buffer, n, 500, replay.generator)
        replay.generator.set_state(state)
        ref, _ = replay.buffer.sampler.sample(replay.buffer.storage, 500)
        assert torch.equal(ours, ref)
        # the total it returns (rho_bar * n, carried by the batch) is the stored rho's sum
        assert total == pytest.approx(float(replay.stored()["rho"].double().sum()), rel=1e-6)
        if zero_rho:
            assert not torch.isin(ours, torch.tensor([3, 4])).any()


def test_sampled_batch_is_consistent_and_flipped_last(dataset):
    """sample() orders flipped transitions last; every entry still matches its slot."""
    replay = OfflineReplay(dataset, 200, flip=True)
    rows = replay.transition_rows()
    vindex = torch.cat([replay.virtual_index(rows, False), replay.virtual_index(rows, True)])
    replay.extend(vindex, rho=torch.arange(1, vindex.numel() + 1, dtype=torch.float32))
    batch = replay.sample(64)
    stored = replay.stored()
    assert torch.equal(batch["vindex"], stored["vindex"][batch["index"]])
    assert torch.equal(batch["rho"], stored["rho"][batch["index"]])
    fl = batch["vindex"] & 1
    assert 0 < fl.sum() < 64 and torch.equal(fl, fl.sort().values)  # flipped ones last
    ref = replay.gather(batch["vindex"])  # the general (scattered) path
    for key in ("pixels", "speed", "last_action", "action", ("next", "pixels"), ("next", "cumulant")):
        assert torch.equal(batch[key], ref[key])
    rows = batch["vindex"] >> 1
    plain = batch["vindex"] & 1 == 0
    assert torch.equal(batch["next", "pixels"][plain], dataset["pixels"][rows[plain] + 1])
    assert torch.equal(batch["pixels"][~plain], dataset["pixels"][rows[~plain]].flip(-1))


# --------------------------------------------------- rho against the formula, by hand
def _rho_by_hand(logit, action, last_action, tau_std, eta_low, eta_high, g_min, rho_range, dims=(0, 1)):
    """rho = tau(a|s) (1 - g) / (g eta(a|s)), g = sigmoid(logit) clamped to [g_min, 1 - g_min],
    tau = N(a; last_action, diag(tau_std^2)), eta uniform on [eta_low, eta_high] (float64),
    both densities over the action dimensions ``dims``."""
    g = np.clip(1.0 / (1.0 + np.exp(-np.asarray(logit, np.float64))), g_min, 1 - g_min)
    d = list(dims)
    a, la, s = (np.asarray(x, np.float64)[..., d] for x in (action, last_action, tau_std))
    tau = np.prod(np.exp(-0.5 * ((a - la) / s) ** 2) / (s * math.sqrt(2 * math.pi)), axis=1)
    eta = 1.0 / np.prod((np.asarray(eta_high, np.float64) - np.asarray(eta_low, np.float64))[d])
    return np.clip(tau * (1 - g) / (g * eta), *rho_range)


def _spread_logits(disc, td, spread: float) -> None:
    """Rescale the discriminator's output layer so that its logits on ``td`` have median 0 and
    standard deviation ``spread`` (a fresh network's are all alike: the g clamp and the rho
    clipping would go unexercised)."""
    last = [m for m in disc.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        disc.eval()
        logit = disc(td.select(*disc.in_keys).clone())["behavior_logit"].reshape(-1)
        disc.train()
        scale = spread / logit.std()
        last.weight.mul_(scale)
        last.bias.sub_(logit.median()).mul_(scale)


def test_ddpg_replay_rho_is_the_formula_of_the_discriminator_output():
    """GVF-DDPG's replay: stored rho = tau (1 - g) / (g eta) with g from the discriminator's
    logit (eval mode), tau = N(last_action, tau_std^2), eta = U(eta box), clamps from the
    config: computed here from the logit, not by ImportanceRatio.compute_rho."""
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    from gvfrl.agents.ddpg import OnlineDDPGAgent
    from gvfrl.agents.ddpg_config import DDPGAlgoConfig
    from gvfrl.data import TransitionReplay

    cfg = OmegaConf.structured(DDPGAlgoConfig(agent="gvf_ddpg", name="gvf_ddpg", light=True,
                                              hidden=[16, 16], g_min=0.05, rho_range=[0.02, 20.0]))
    torch.manual_seed(0)
    agent = OnlineDDPGAgent(cfg, 100.0)
    n = 24
    g = torch.Generator().manual_seed(3)
    last = 1.6 * torch.rand(n, 2, generator=g) - 0.8
    action = (last + 0.25 * torch.randn(n, 2, generator=g)).clamp(-1, 1)
    obs = lambda: {"pixels": torch.randint(0, 256, (n, 1, 64, 128), dtype=torch.uint8, generator=g),  # noqa: E731
                   "speed": 100 * torch.rand(n, 1, generator=g)}
    nxt = {**obs(), "last_action": action, "cumulant": torch.rand(n, 2, generator=g),
           "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool)}
    td = TensorDict({**obs(), "last_action": last, "action": action, "next": TensorDict(nxt, [n])}, [n])
    _spread_logits(agent.discriminator, td, 3.0)
    with torch.no_grad():
        agent.discriminator.eval()
        logit = agent.discriminator(td.select(*agent.discriminator.in_keys).clone())["behavior_logit"]
        agent.discriminator.train()
    ref = _rho_by_hand(logit.reshape(n).numpy(), action.numpy(), last.numpy(), cfg.tau_std,
                       cfg.eta_low, cfg.eta_high, cfg.g_min, cfg.rho_range)
    assert (ref == cfg.rho_range[0]).any() and (ref == cfg.rho_range[1]).any()  # clips exercised
    assert ((ref > cfg.rho_range[0]) & (ref < cfg.rho_range[1])).sum() >= n // 3
    gl = np.clip(1 / (1 + np.exp(-logit.double().numpy())), cfg.g_min, 1 - cfg.g_min)
    assert (gl == cfg.g_min).any() or (gl == 1 - cfg.g_min).any()  # the g clamp exercised
    replay = TransitionReplay(64, importance=agent.importance(), generator=torch.Generator().manual_seed(0))
    replay.extend(td)
    np.testing.assert_allclose(replay.buffer.storage[:n]["rho"].numpy(), ref, rtol=2e-4)
    assert agent.discriminator.training  # evaluated in eval mode, mode restored


def _disc_rho_by_hand(disc, dataset, vindex, cfg):
    """The rho of virtual indices under ``disc`` by hand: dataset rows gathered and mirrored
    here (odd index: image flipped left-right, steering and last steering negated)."""
    from tensordict import TensorDict

    v = vindex.numpy()
    r, flipped = v >> 1, torch.from_numpy((v & 1).astype(bool))
    pixels = dataset["pixels"][torch.from_numpy(r)].clone()
    pixels[flipped] = pixels[flipped].flip(-1)
    sign = torch.where(flipped, -1.0, 1.0)
    action = dataset["action"][torch.from_numpy(r)].clone()
    last = dataset["last_action"][torch.from_numpy(r)].clone()
    action[:, 0] *= sign
    last[:, 0] *= sign
    td = TensorDict({"pixels": pixels, "speed": dataset["speed"][torch.from_numpy(r)].unsqueeze(-1),
                     "last_action": last, "action": action}, [len(v)])
    with torch.no_grad():
        was = disc.training
        disc.eval()
        logit = disc(td)["behavior_logit"].reshape(-1).double().numpy()
        disc.train(was)
    return _rho_by_hand(logit, action.numpy(), last.numpy(), cfg.tau_std, cfg.eta_low, cfg.eta_high,
                        cfg.g_min, cfg.rho_range, cfg.tau_dims)


@pytest.mark.usefixtures("one_torch_thread")
def test_refresh_every_recomputes_stored_rho_during_training(tmp_path):
    """GVFTrainConfig.refresh_every = k: training itself recomputes every stored rho at step
    k (before that step's updates), with the discriminator as it is then; before step k the
    warmup items keep the rho of the initial discriminator. Checked against rho by hand."""
    import copy

    from gvfrl.gvf import GVFTrainConfig, GVFTrainer

    h, w, k = 12, 24, 4
    ds = make_synthetic_dataset(120, h, w, n_bags=3, seed=5, path=tmp_path / "data")
    cfg = GVFTrainConfig(capacity=400, warmup=48, batch_size=16, total_updates=k + 1, light=True,
                         image_hw=(h, w), push_chunk=8, push_per_update=8, refresh_every=k,
                         lr_behavior=3e-2, seed=3, tau_std=(0.6, 0.3), rho_range=(0.0, 1e4))
    trainer = GVFTrainer.offline(cfg, ds)
    disc0 = copy.deepcopy(trainer.discriminator)
    trainer.train(k)  # steps 0 .. k-1: no refresh
    disc_k = copy.deepcopy(trainer.discriminator)
    stored = trainer.replay.stored()
    warm = stored["vindex"][: cfg.warmup]
    np.testing.assert_allclose(stored["rho"][: cfg.warmup].numpy(), _disc_rho_by_hand(disc0, ds, warm, cfg),
                               rtol=2e-4)
    # ... and the discriminator has moved since: its rho differ from the stored ones
    assert not np.allclose(_disc_rho_by_hand(disc_k, ds, warm, cfg), stored["rho"][: cfg.warmup].numpy(),
                           rtol=1e-2)
    trainer.train(1)  # step k: feed, refresh with disc_k, then update
    stored = trainer.replay.stored()
    assert len(stored) == cfg.warmup + k * cfg.push_per_update
    np.testing.assert_allclose(stored["rho"].numpy(), _disc_rho_by_hand(disc_k, ds, stored["vindex"], cfg),
                               rtol=2e-4)


@pytest.mark.usefixtures("one_torch_thread")
def test_a_tau_over_the_steering_stores_the_steering_ratio(tmp_path):
    """algo.gvf.tau_dims=[0]: the discriminator reads the steering alone and the stored rho is
    N(a_steer; last_steer, std^2) (1 - g) / (g / (eta_high - eta_low)_steer), by hand. The
    proposal is 1.5 m/s wide in speed, so a density counted over both dimensions fails."""
    import copy

    from gvfrl.gvf import GVFTrainConfig, GVFTrainer

    h, w, k = 12, 24, 3
    ds = make_synthetic_dataset(120, h, w, n_bags=3, seed=6, path=tmp_path / "data")
    cfg = GVFTrainConfig(capacity=400, warmup=48, batch_size=16, total_updates=k + 1, light=True,
                         image_hw=(h, w), push_chunk=8, push_per_update=8, refresh_every=k, lr_behavior=3e-2,
                         seed=3, tau_std=(0.6, 0.3), tau_dims=(0,), eta_high=(math.pi / 2, 1.5),
                         rho_range=(0.0, 1e4))
    trainer = GVFTrainer.offline(cfg, ds)
    head = trainer.discriminator.module.head[0]
    assert head.in_features == trainer.discriminator.module.encoder.out_features + 1
    trainer.train(k)
    disc_k = copy.deepcopy(trainer.discriminator)
    trainer.train(1)  # refreshes every stored rho with disc_k
    stored = trainer.replay.stored()
    ref = _disc_rho_by_hand(disc_k, ds, stored["vindex"], cfg)
    np.testing.assert_allclose(stored["rho"].numpy(), ref, rtol=2e-4)
    both = _rho_by_hand(np.zeros(1), [[0.1, 0.4]], [[0.0, 0.2]], cfg.tau_std, cfg.eta_low, cfg.eta_high,
                        cfg.g_min, cfg.rho_range)
    one = _rho_by_hand(np.zeros(1), [[0.1, 0.4]], [[0.0, 0.2]], cfg.tau_std, cfg.eta_low, cfg.eta_high,
                       cfg.g_min, cfg.rho_range, cfg.tau_dims)
    assert abs(both[0] / one[0] - 1) > 0.1  # the two formulas differ on these actions
    with pytest.raises(ValueError, match="tau_dims"):
        GVFTrainConfig(tau_dims=(2,))
    from gvfrl.modules.networks import make_behavior_discriminator
    with pytest.raises(ValueError, match=r"reads action dimensions all but tau_dims is \[0\]"):
        GVFTrainer.offline(cfg, ds, discriminator=make_behavior_discriminator(h, w, light=True))
