"""replay.storage=device: the device-resident offline replay against the host (memmap) path.

On this CPU machine ``device`` means an in-memory copy; it is the same code as on CUDA."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gvfrl.data import DeviceOfflineReplay, OfflineReplay, make_offline_replay
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.gvf import GVFTrainConfig, GVFTrainer

pytestmark = pytest.mark.usefixtures("one_torch_thread")

H, W = 12, 24


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(60, H, W, n_bags=3, seed=4, path=tmp_path_factory.mktemp("ds") / "data")


def _pair(dataset, capacity=500):
    host = OfflineReplay(dataset, capacity, flip=True)
    dev = DeviceOfflineReplay(dataset, capacity, flip=True, device="cpu")
    return host, dev


def test_gather_equals_the_host_gather(dataset):
    host, dev = _pair(dataset)
    rows = host.transition_rows()
    vindex = host.virtual_index(rows, torch.arange(rows.numel()) % 3 == 0)  # mirrored ones mixed in
    a, b = host.gather(vindex), dev.gather(vindex)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a.get(key).contiguous(), b.get(key)), key
    # the mirrored image really is mirrored, and the steering negated
    i = 0  # vindex[0] is flipped (0 % 3 == 0)
    r = int(rows[0])
    assert torch.equal(b["pixels"][i], dataset["pixels"][r].flip(-1))
    assert b["action"][i, 0] == -dataset["action"][r, 0] and b["action"][i, 1] == dataset["action"][r, 1]


def test_fifo_content_equals_the_host_fifo(dataset):
    host, dev = _pair(dataset, capacity=40)
    rows = host.transition_rows()
    g = torch.Generator().manual_seed(0)
    for chunk in host.virtual_index(rows).split(13):
        rho = torch.rand(chunk.numel(), generator=g) + 0.1
        host.extend(chunk, rho=rho)
        dev.extend(chunk, rho=rho)
    assert len(dev) == len(host) == 40
    assert torch.equal(dev.stored()["vindex"], host.stored()["vindex"])
    assert torch.equal(dev.stored()["rho"], host.stored()["rho"])
    assert dev.rho_bar == pytest.approx(host.rho_bar, rel=1e-6)
    assert dev.rho_ess == pytest.approx(host.rho_ess, rel=1e-6) and 0 < host.rho_ess < 1


def test_draw_is_proportional_to_rho_and_skips_zero(dataset):
    _, dev = _pair(dataset)
    rows = dev.transition_rows()[:8]
    rho = torch.tensor([1.0, 2.0, 0.0, 4.0, 1.0, 0.5, 3.0, 0.0])
    dev.extend(dev.virtual_index(rows), rho=rho)
    counts = torch.zeros(8)
    for _ in range(50):
        b = dev.sample(2000, "rho")
        counts += torch.bincount(b["index"], minlength=8).float()
        assert torch.allclose(b["rho_bar"], torch.tensor(rho.mean().item()))
        assert torch.equal(b["rho"], rho[b["index"]])
    assert counts[2] == 0 and counts[7] == 0
    expected = rho / rho.sum() * counts.sum()
    nz = expected > 0
    chi2 = float(((counts[nz] - expected[nz]) ** 2 / expected[nz]).sum())
    assert chi2 < 22.5  # 5 degrees of freedom: p = 0.0004; a uniform draw gives thousands


def test_make_offline_replay_chooses_the_storage(dataset):
    assert type(make_offline_replay(dataset, 10, storage="auto", device="cpu")) is OfflineReplay
    assert type(make_offline_replay(dataset, 10, storage="device", device="cpu")) is DeviceOfflineReplay
    with pytest.raises(ValueError, match="replay storage 'gpu'"):
        make_offline_replay(dataset, 10, storage="gpu")


def _cfg(**kw):
    base = dict(capacity=80, warmup=40, batch_size=16, total_updates=12, light=True, image_hw=(H, W), push_chunk=8,
                push_per_update=2, log_every=3, checkpoint_every=6, seed=3, lr_gvf=1e-3, lr_behavior=1e-3)
    base.update(kw)
    return GVFTrainConfig(**base)


def test_gvf_trainer_on_the_device_replay_resumes_exactly(dataset, tmp_path):
    full = GVFTrainer.offline(_cfg(), dataset, out_dir=tmp_path / "full", replay_storage="device")
    assert isinstance(full.replay, DeviceOfflineReplay)
    trace = full.train()
    assert len(trace) == 12 and all(np.isfinite(r["loss_gvf"]) for r in trace)
    part = GVFTrainer.offline(_cfg(total_updates=6), dataset, out_dir=tmp_path / "part", replay_storage="device")
    part.train()
    resumed = GVFTrainer.offline(_cfg(), dataset, out_dir=tmp_path / "part", replay_storage="device")
    assert resumed.resume() and resumed.step == 6
    rest = resumed.train()
    assert rest == trace[6:]
    host = GVFTrainer.offline(_cfg(), dataset, out_dir=tmp_path / "part", replay_storage="host")
    with pytest.raises(ValueError, match="device-resident replay"):
        host.resume()


def test_a_chunk_larger_than_the_capacity_keeps_the_newest(dataset):
    """The FIFO after a chunk longer than the buffer equals the host FIFO's (cursor included)."""
    host, dev = _pair(dataset, capacity=5)
    rows = host.transition_rows()
    vindex = host.virtual_index(rows[:12])
    for chunk in (vindex[:3], vindex[3:10], vindex[10:12]):
        rho = torch.ones(chunk.numel())
        host.extend(chunk, rho=rho)
        dev.extend(chunk, rho=rho)
    assert torch.equal(dev.stored()["vindex"], host.stored()["vindex"])
