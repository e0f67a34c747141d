"""The pipeline's stages: each runs once, a finished stage is skipped, an interrupted one is
redone, and each stage gets typed values (not override strings) from the pipeline config."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir  # the fixture keeps Hydra initialised

import gvfrl.pipeline as pipeline

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def cfg(tmp_path):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        c = compose("pipeline", overrides=[f"out={tmp_path / 'demo'}", "train_roads=[circle,kidney]",
                                           "seconds_per_bag=12.5", "train_overrides=['algo.gvf.total_updates=7']"])
        yield c


class Recorder:
    def __init__(self, write):
        self.calls = []
        self.write = write

    def __call__(self, config):
        self.calls.append(config)
        self.write(config)


def test_collect_runs_once_and_redoes_an_interrupted_collection(cfg, monkeypatch, tmp_path):
    import gvfrl.bags.collect as collect_mod

    def write(c):
        Path(c.out).mkdir(parents=True, exist_ok=True)
        (Path(c.out) / "a.bag").write_text("bag")
    rec = Recorder(write)
    monkeypatch.setattr(collect_mod, "collect", rec)
    out = Path(cfg.out)
    bags = pipeline._collect(cfg, out)
    assert len(rec.calls) == 1 and (bags / "DONE").exists()
    c = rec.calls[0]
    assert c.out == str(bags) and list(c.roads) == ["circle", "kidney"] and c.seconds_per_bag == 12.5
    pipeline._collect(cfg, out)  # finished: skipped
    assert len(rec.calls) == 1
    (bags / "DONE").unlink()  # a collection killed before it finished
    (bags / "partial.bag").write_text("half")
    pipeline._collect(cfg, out)
    assert len(rec.calls) == 2 and not (bags / "partial.bag").exists() and (bags / "DONE").exists()


def test_process_and_train_are_skipped_once_complete(cfg, monkeypatch):
    import gvfrl.bags.build as build_mod
    import gvfrl.train as train_mod
    out = Path(cfg.out)
    bags = out / "bags"
    bags.mkdir(parents=True)

    def write_ds(c):
        Path(c.out).mkdir(parents=True, exist_ok=True)
        (Path(c.out) / "meta.json").write_text("{}")
    proc = Recorder(write_ds)
    monkeypatch.setattr(build_mod, "build_dataset", proc)

    def write_policy(c):
        Path(c.out_dir).mkdir(parents=True, exist_ok=True)
        (Path(c.out_dir) / "policy.pt").write_text("policy")
    train = Recorder(write_policy)
    monkeypatch.setattr(train_mod, "run", train)
    ds = pipeline._process(cfg, out, bags)
    pipeline._process(cfg, out, bags)
    assert len(proc.calls) == 1 and list(proc.calls[0].inputs) == [str(bags)]
    assert proc.calls[0].roads_file == str(bags / "roads.yaml")
    policy = pipeline._train(cfg, out, ds, "gvf_bcq")
    pipeline._train(cfg, out, ds, "gvf_bcq")
    assert len(train.calls) == 1 and policy == out / "train" / "policy.pt"
    t = train.calls[0]
    assert t.algo.name == "gvf_bcq" and t.dataset == str(ds) and t.out_dir == str(out / "train")
    assert t.algo.gvf.total_updates == 7  # the user's override string still applies
    assert t.device == cfg.device and t.seed == cfg.seed
    pipeline._train(cfg, out, ds, "e2e_bcq")  # another method is its own stage
    assert len(train.calls) == 2 and train.calls[1].out_dir == str(out / "train_e2e")
