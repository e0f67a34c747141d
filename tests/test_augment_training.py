"""algo.gvf.augment / algo.bcq.augment: the batch augmentations wired into the trainers."""

from __future__ import annotations

import pytest
import torch

from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer, ImageTransitions, make_e2e_extractor
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.gvf import GVFTrainConfig, GVFTrainer

pytestmark = pytest.mark.usefixtures("one_torch_thread")
H, W = 12, 24


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(60, H, W, n_bags=3, seed=5, path=tmp_path_factory.mktemp("ds") / "data")


def cfg(**kw):
    base = dict(capacity=80, warmup=40, batch_size=16, total_updates=8, light=True, image_hw=(H, W), push_chunk=8,
                log_every=4, checkpoint_every=4, seed=2, lr_gvf=1e-3, lr_behavior=1e-3)
    base.update(kw)
    return GVFTrainConfig(**base)


def test_gvf_augment_changes_the_batches_and_resumes_exactly(dataset, tmp_path):
    plain = GVFTrainer.offline(cfg(), dataset).train()
    aug = GVFTrainer.offline(cfg(augment=["flip", "shift", "photometric"]), dataset, out_dir=tmp_path / "a")
    trace = aug.train()
    assert aug.augmentations == ("shift", "photometric")
    assert trace != plain  # the same draws of transitions, other images
    part = GVFTrainer.offline(cfg(total_updates=4, augment=["shift", "photometric"]), dataset, out_dir=tmp_path / "b")
    part.train()
    resumed = GVFTrainer.offline(cfg(augment=["shift", "photometric"]), dataset, out_dir=tmp_path / "b")
    assert resumed.resume() and resumed.step == 4
    assert resumed.train() == trace[4:]  # the augmentation generator is checkpointed


def test_gvf_augment_sees_the_augmented_images(dataset, monkeypatch):
    """The learner receives the augmented batch (shift moves the image content)."""
    tr = GVFTrainer.offline(cfg(augment=["shift"]), dataset)
    seen = {}
    learn = tr._learn

    def spy(gvf_batch, behavior_batch):
        seen["gvf"] = gvf_batch.get("pixels").clone()
        seen["vindex"] = gvf_batch.get("vindex").clone()
        return learn(gvf_batch, behavior_batch)

    tr._learn = spy
    tr.train_step()
    raw = tr.replay.gather(seen["vindex"]).get("pixels")
    assert seen["gvf"].shape == raw.shape and not torch.equal(seen["gvf"], raw)


def test_bad_augment_settings_are_named():
    with pytest.raises(ValueError, match="GVFTrainConfig.augment: unknown augmentation"):
        cfg(augment=["rotate"])
    with pytest.raises(ValueError, match="lists 'flip' but flip is false"):
        cfg(augment=["flip"], flip=False)
    with pytest.raises(ValueError, match="the flip is BCQTrainConfig.flip"):
        BCQTrainConfig(augment=["flip"])


def test_e2e_bcq_augments_images_and_gvf_bcq_refuses(dataset):
    bcfg = BCQTrainConfig(total_updates=3, batch_size=8, hidden=16, light=True, log_every=1, checkpoint_every=0,
                          augment=["shift", "photometric"])
    ext = make_e2e_extractor(H, W, light=True)
    tr = BCQTrainer(bcfg, ImageTransitions(dataset), ext.module.out_features, feature_extractor=ext)
    assert len(tr.train()) == 3
    with pytest.raises(ValueError, match="GVF-BCQ learns on psi"):
        BCQTrainer(bcfg, ImageTransitions(dataset), 11)
