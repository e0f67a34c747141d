"""GVFTrainer: kill + resume equals an uninterrupted run, NaN handling, CSV logs, online feeder."""

from __future__ import annotations

import csv
import dataclasses
import math

import pytest
import torch
from tensordict import TensorDict

from gvfrl.data import ImportanceRatio, TransitionReplay
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.gvf import GVFTrainConfig, GVFTrainer, NonFiniteLossError, OnlineFeeder
from gvfrl.gvf.policies import LastActionGaussian, UniformBox
from gvfrl.modules import make_behavior_discriminator, make_gvf_predictor

pytestmark = pytest.mark.usefixtures("one_torch_thread")

H, W = 12, 24



def config(**kw):
    base = dict(
        capacity=96, warmup=48, batch_size=16, total_updates=40, light=True, image_hw=(H, W),
        push_chunk=8, push_per_update=2, log_every=5, checkpoint_every=15, seed=7, lr_gvf=1e-3, lr_behavior=1e-3,
    )
    base.update(kw)
    return GVFTrainConfig(**base)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(40, H, W, n_bags=3, seed=1, path=tmp_path_factory.mktemp("ds") / "data")


def params(trainer):
    return torch.cat([p.detach().flatten() for p in trainer.gvf_loss.parameters()] + [p.detach().flatten() for p in trainer.behavior_loss.parameters()])


@pytest.mark.parametrize("rate", ["push_per_update", "data_passes", "target_network"])
def test_resume_equals_uninterrupted(dataset, tmp_path, rate):
    # data_passes=2.3: a fractional push rate ((2.3 * 74 - 48) / 39 = 3.13 per update);
    # target_network: the bootstrap target's parameters travel with the checkpoint
    cfg = {"push_per_update": config(), "data_passes": config(push_per_update=1, data_passes=2.3),
           "target_network": config(gvf_target_rate=0.2)}[rate]
    full = GVFTrainer.offline(cfg, dataset, out_dir=tmp_path / "full")
    trace_full = full.train()
    assert len(trace_full) == 40
    assert full.replay.capacity == len(full.replay)  # the FIFO wrapped around
    assert full.feeder.epoch >= 1  # the data were cycled

    killed = GVFTrainer.offline(cfg, dataset, out_dir=tmp_path / "run")
    step = killed.train_step

    def step_then_die():
        record = step()
        if killed.step == 22:  # killed after step 22: the checkpoint of step 15 survives
            raise KeyboardInterrupt
        return record

    killed.train_step = step_then_die
    with pytest.raises(KeyboardInterrupt):
        killed.train()
    trace_a = killed.history
    assert len(trace_a) == 22
    del killed
    torch.manual_seed(12345)  # a fresh process would start from other RNG states
    resumed = GVFTrainer.offline(cfg, dataset, out_dir=tmp_path / "run")
    assert resumed.resume()
    assert resumed.step == 15
    trace_b = resumed.train()
    assert trace_a[:15] + trace_b == trace_full  # exact float equality
    assert torch.equal(params(resumed), params(full))
    assert torch.equal(resumed.replay.stored()["vindex"], full.replay.stored()["vindex"])
    # CSV rows written by the killed run after its checkpoint were dropped: no duplicates
    with open(tmp_path / "run" / "gvf" / "scalars" / "loss_gvf.csv") as f:
        steps = [int(r[0]) for r in csv.reader(f)]
    assert steps == list(range(5, 41, 5))
    with open(tmp_path / "full" / "gvf" / "scalars" / "loss_gvf.csv") as f:
        full_rows = list(csv.reader(f))
    with open(tmp_path / "run" / "gvf" / "scalars" / "loss_gvf.csv") as f:
        assert list(csv.reader(f)) == full_rows


def test_gvf_target_network_moves_by_the_soft_update(dataset):
    # gvf_target_rate r: after each update the target is (1 - r) target + r theta, exactly
    # (a target left at its start, or set to theta, fails); r = 0 keeps none (the paper's)
    assert GVFTrainer.offline(config(), dataset).learner.gvf_target is None
    trainer = GVFTrainer.offline(config(gvf_target_rate=0.25, total_updates=3), dataset)
    loss = trainer.learner.gvf_loss
    params = lambda td: [p.detach().clone() for p in td.values(True, True)]  # noqa: E731
    target = params(loss.target_predictor_params)
    assert all(torch.equal(a, b) for a, b in zip(target, params(loss.predictor_params)))
    for _ in range(3):
        trainer.train(1, trace=False)
        theta = params(loss.predictor_params)
        target = [0.75 * t + 0.25 * p for t, p in zip(target, theta)]
        now = params(loss.target_predictor_params)
        assert all(torch.allclose(a, b, atol=1e-7) for a, b in zip(now, target))
        assert not all(torch.equal(a, b) for a, b in zip(now, theta))
    with pytest.raises(ValueError, match="gvf_target_rate = 1.5"):
        GVFTrainer.offline(config(gvf_target_rate=1.5), dataset)


def test_history_keeps_the_newest_records_in_order(dataset):
    # a ring of 7 rows written 19 times: the history is the trace's last 7 records, oldest
    # first (an off-by-one in the ring's start, or rows read in storage order, fails)
    trainer = GVFTrainer.offline(config(total_updates=19, history_size=7), dataset)
    trace = trainer.train(5)
    assert trainer.history == trace  # not yet wrapped: all 5, and exactly the step records
    trace += trainer.train()
    assert len(trace) == 19 and trainer.history == trace[-7:]
    assert len({r["loss_gvf"] for r in trace}) > 7  # the records differ from step to step


def test_resume_refuses_another_config(dataset, tmp_path):
    GVFTrainer.offline(config(total_updates=3), dataset, out_dir=tmp_path).train()
    other = GVFTrainer.offline(config(total_updates=6, capacity=64), dataset, out_dir=tmp_path)
    with pytest.raises(ValueError, match="capacity: checkpoint 96 != now 64"):
        other.resume()
    longer = GVFTrainer.offline(config(total_updates=6), dataset, out_dir=tmp_path)
    assert longer.resume() and longer.step == 3  # a longer run may continue a shorter one


def test_resume_treats_a_field_the_checkpoint_predates_as_its_default(dataset, tmp_path):
    from gvfrl.training.checkpoint import load_checkpoint, save_atomic
    GVFTrainer.offline(config(total_updates=3), dataset, out_dir=tmp_path).train()
    path = tmp_path / "checkpoint.pt"
    state = load_checkpoint(path)
    del state["config"]["data_passes"]  # a checkpoint written before the field existed
    save_atomic(state, path)
    changed = GVFTrainer.offline(config(total_updates=6, push_per_update=1, data_passes=1.7), dataset, out_dir=tmp_path)
    with pytest.raises(ValueError, match="data_passes: checkpoint 0.0 != now 1.7"):
        changed.resume()
    same = GVFTrainer.offline(config(total_updates=6), dataset, out_dir=tmp_path)
    assert same.resume() and same.step == 3


def test_logs_the_paper_curves(dataset, tmp_path):
    trainer = GVFTrainer.offline(config(total_updates=10), dataset, out_dir=tmp_path)
    trainer.train()
    names = {p.stem for p in (tmp_path / "gvf" / "scalars").glob("*.csv")}
    gvfs = [f"td_error_{c}@{g:g}" for c in ("alpha", "beta") for g in (0.0, 0.5, 0.9, 0.95)]
    assert names == {*gvfs, "loss_gvf", "loss_behavior", "behavior_accuracy", "rho_bar", "rho_ess", "buffer_size"}
    with open(tmp_path / "gvf" / "scalars" / "buffer_size.csv") as f:
        sizes = [float(r[1]) for r in csv.reader(f)]
    assert len(sizes) == 2 and sizes[-1] == len(trainer.replay)
    with open(tmp_path / "gvf" / "scalars" / "rho_bar.csv") as f:
        last_rho_bar = float(list(csv.reader(f))[-1][1])
    assert last_rho_bar == pytest.approx(trainer.replay.rho_bar, rel=1e-6)
    with open(tmp_path / "gvf" / "scalars" / "rho_ess.csv") as f:
        last_ess = float(list(csv.reader(f))[-1][1])
    rho = trainer.replay.stored_rho().double()
    assert last_ess == pytest.approx(float(rho.sum() ** 2 / (len(rho) * (rho ** 2).sum())), rel=1e-6)
    stats = trainer.rho_stats()
    assert stats["rho_bar"] == pytest.approx(trainer.replay.rho_bar, rel=1e-6)
    assert stats["rho_ess"] == pytest.approx(last_ess, rel=1e-6)
    assert stats["rho_at_clip"] == pytest.approx(float((rho >= trainer.config.rho_range[1]).double().mean()))


def test_nonfinite_loss_saves_checkpoint_and_names_term(tmp_path):
    ds = make_synthetic_dataset(40, H, W, n_bags=3, seed=1).to_tensordict()
    ds["alpha"][:] = float("nan")
    ds = ds.memmap(tmp_path / "data")
    trainer = GVFTrainer.offline(config(), ds, out_dir=tmp_path / "out")
    with pytest.raises(NonFiniteLossError, match=r"'loss_gvf' is nan at step 0"):
        trainer.train()
    assert (tmp_path / "out" / "nonfinite_step0.pt").exists()


def test_refresh_rho_option(dataset, tmp_path):
    trainer = GVFTrainer.offline(config(total_updates=12, refresh_every=5), dataset)
    trainer.train()
    trainer.replay.refresh_rho()
    stored = trainer.replay.stored()
    expected = trainer.replay.importance.compute_rho(trainer.replay.gather(stored["vindex"], with_next=False))
    torch.testing.assert_close(stored["rho"], expected)


def test_online_feeder_with_transition_replay():
    """An online source (a generator of transition batches, like a collector) drives the trainer."""
    cfg = config(warmup=32, capacity=64, total_updates=6, push_per_update=4)
    torch.manual_seed(0)
    pred = make_gvf_predictor(H, W, 8, light=True)
    disc = make_behavior_discriminator(H, W, light=True)
    ir = ImportanceRatio(disc, LastActionGaussian(cfg.tau_std), UniformBox.jackal())
    replay = TransitionReplay(cfg.capacity, importance=ir)

    def source():
        g = torch.Generator().manual_seed(0)
        while True:
            n = 8

            def obs():
                return {"pixels": torch.randint(0, 256, (n, 1, H, W), dtype=torch.uint8, generator=g),
                        "speed": torch.rand(n, 1, generator=g), "last_action": torch.rand(n, 2, generator=g) * 0.5}

            yield TensorDict(
                {**obs(), "action": torch.rand(n, 2, generator=g) * 0.5,
                 "next": {**obs(), "cumulant": torch.rand(n, 2, generator=g),
                          "terminated": torch.zeros(n, 1, dtype=torch.bool), "done": torch.zeros(n, 1, dtype=torch.bool)}},
                [n],
            )

    trainer = GVFTrainer(cfg, replay=replay, feeder=OnlineFeeder(source), predictor=pred, discriminator=disc)
    trace = trainer.train()
    assert len(trace) == 6
    assert trainer.pushed == 56 == len(replay)  # warmup 32 + 5 steps x 4 = 52, in whole chunks of 8
    stored = replay.buffer.storage[: len(replay)]
    assert (stored["rho"] > 0).all() and trainer.feeder.n_chunks == trainer.pushed // 8


def test_config_validation():
    with pytest.raises(ValueError, match="warmup"):
        GVFTrainConfig(warmup=10, capacity=5)
    with pytest.raises(ValueError, match="correction"):
        GVFTrainConfig(correction="is")
    assert dataclasses.asdict(GVFTrainConfig())["gammas"] == (0.0, 0.5, 0.9, 0.95)
    paper = GVFTrainConfig()
    assert (paper.capacity, paper.warmup, paper.batch_size, paper.lr_gvf) == (500_000, 100_000, 128, 1e-4)


def test_data_passes_reads_every_transition_once(dataset):
    """data_passes=1 pushes one whole pass (flipped copies included) within the run, where the
    default one push per update reads only the warm-up plus one item per update."""
    n_items = 2 * int((~dataset.get("done").as_subclass(torch.Tensor)[:-1]).sum())  # the last row starts none
    short = GVFTrainer.offline(config(total_updates=10, push_per_update=1, capacity=512), dataset)
    assert short.planned_passes() == pytest.approx((48 + 9) / n_items)
    short.train()
    assert short.pushed < n_items and short.data_read()["data_passes_read"] < 1
    full = GVFTrainer.offline(config(total_updates=10, push_per_update=1, data_passes=1.0, capacity=512), dataset)
    assert full.push_rate == pytest.approx((n_items - 48) / 9)  # read before the 10th update
    assert full.planned_passes() == pytest.approx(1.0)
    full.train()
    stored = set(full.replay.stored()["vindex"].tolist())
    assert len(stored) == n_items == full.feeder.n_items  # every transition and its mirror, none twice
    assert full.pushed - n_items < 8 and full.data_read()["data_passes_read"] == pytest.approx(full.pushed / n_items)


def test_data_passes_fractional_rate_and_errors(dataset):
    trainer = GVFTrainer.offline(config(total_updates=40, push_per_update=1, data_passes=1.5, capacity=512), dataset)
    rate = trainer.push_rate
    assert rate != int(rate)  # a fraction of a transition per update
    for _ in range(7):
        trainer.train_step()
    # the buffer holds warmup + 6 * (goal - warmup) // 39 items (goal = ceil(1.5 * 74)), rounded up
    # to whole chunks of 8
    target = 48 + 6 * (math.ceil(1.5 * 74) - 48) // 39
    assert target <= trainer.pushed < target + 8
    with pytest.raises(ValueError, match="push_per_update must stay 1"):
        config(data_passes=1.0, push_per_update=2)
    with pytest.raises(ValueError, match="data_passes"):
        config(data_passes=-1.0)
    with pytest.raises(ValueError, match="needs cycle_data=true"):
        config(data_passes=1.7, cycle_data=False)
    cfg = config(data_passes=1.0, push_per_update=1)
    pred, disc = make_gvf_predictor(H, W, 8, light=True), make_behavior_discriminator(H, W, light=True)
    with pytest.raises(ValueError, match="no fixed size"):
        GVFTrainer(cfg, replay=TransitionReplay(64), feeder=OnlineFeeder(lambda: iter(())), predictor=pred,
                   discriminator=disc)


def test_data_passes_reads_the_last_transition_without_flip(dataset):
    """One pass without the flip, one transition per chunk: the goal is an odd count of items,
    which a float rate could round one short of; the integer schedule stores every one."""
    trainer = GVFTrainer.offline(config(total_updates=10000, push_per_update=1, data_passes=1.0, flip=False,
                                        push_chunk=1, warmup=16, capacity=512), dataset)
    n = trainer.feeder.n_items
    assert n % 2 == 1
    assert trainer._push_target(trainer.total - 1) == n and trainer.planned_passes() == 1.0
