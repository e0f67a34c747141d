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
        c = compose("pipeline", overrides=[f"out={tmp_path / 'demo'}", "train_roads=[circle,kidney]", "notice=''",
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
    policy = pipeline._train(cfg, out, ds, "gvf_bcq", cfg.seed)
    pipeline._train(cfg, out, ds, "gvf_bcq", cfg.seed)
    assert len(train.calls) == 1 and policy == out / "train" / "policy.pt"
    t = train.calls[0]
    assert t.algo.name == "gvf_bcq" and t.dataset == str(ds) and t.out_dir == str(out / "train")
    assert t.algo.gvf.total_updates == 7  # the user's override string still applies
    assert t.device == cfg.device and t.seed == cfg.seed
    pipeline._train(cfg, out, ds, "e2e_bcq", cfg.seed)  # another method is its own stage
    assert len(train.calls) == 2 and train.calls[1].out_dir == str(out / "train_e2e")


def test_several_training_seeds_share_one_dataset_and_report_intervals(cfg, monkeypatch):
    """train_seeds=[3, 5]: one collection and dataset; each learned method trained and evaluated
    once per seed (with that seed) in seed<k> folders; a controller evaluated once; results.md
    starts with the over-seeds report."""
    import gvfrl.bags.build as build_mod
    import gvfrl.bags.collect as collect_mod
    import gvfrl.evaluation as evaluation_mod
    import gvfrl.train as train_mod
    from gvfrl.evaluation.outputs import SUMMARY_COLUMNS, write_summary_csv
    cfg.train_seeds = [3, 5]
    cfg.methods = ["gvf_bcq", "e2e_bcq", "mpc"]
    cfg.preview = False
    monkeypatch.setattr(collect_mod, "collect", Recorder(lambda c: Path(c.out).mkdir(parents=True)))
    monkeypatch.setattr(build_mod, "build_dataset", Recorder(
        lambda c: (Path(c.out).mkdir(parents=True), (Path(c.out) / "meta.json").write_text("{}"))))

    def write_policy(c):
        Path(c.out_dir).mkdir(parents=True, exist_ok=True)
        (Path(c.out_dir) / "policy.pt").write_text(f"seed {c.seed}")
    train = Recorder(write_policy)
    monkeypatch.setattr(train_mod, "run", train)
    evals = []

    def fake_evaluate(c, out_dir):
        evals.append(c)
        seed_reward = {3: 2.0, 5: 2.4}.get(c.seed, 1.0) + (0.5 if c.policy.label == "GVF-BCQ" else 0.0)
        row = {k: 0.0 for k in SUMMARY_COLUMNS}
        row.update(run="r", experiment=f"{c.policy.label}-0.4-CCW", method=c.policy.label, road="rectangle_round",
                   base_road="rectangle_round", damaged=False, direction="ccw", max_speed=0.4, seed=1,
                   reward_per_s=seed_reward, left_lane=False, steps=10, duration_s=90.0)
        write_summary_csv(Path(out_dir) / "summary.csv", [row])
    monkeypatch.setattr(evaluation_mod, "evaluate", fake_evaluate)
    monkeypatch.setattr("gvfrl.evaluation.plots.plot_evaluation", lambda *a, **k: [])
    out = Path(cfg.out)
    results = pipeline.run_pipeline(cfg)
    assert sorted((Path(c.out_dir).relative_to(out).as_posix(), c.seed) for c in train.calls) == [
        ("train/seed3", 3), ("train/seed5", 5), ("train_e2e/seed3", 3), ("train_e2e/seed5", 5)]
    assert sorted((Path(c.out_dir).relative_to(out).as_posix(), c.seed) for c in evals) == [
        ("eval/e2e_bcq/seed3", 3), ("eval/e2e_bcq/seed5", 5), ("eval/gvf_bcq/seed3", 3),
        ("eval/gvf_bcq/seed5", 5), ("eval/mpc", cfg.seed)]
    gvf_policy = next(c for c in evals if c.policy.label == "GVF-BCQ" and c.seed == 5).policy.path
    assert Path(gvf_policy).read_text() == "seed 5"  # each seed evaluates its own policy
    text = results.read_text()
    assert text.startswith("# gvfrl pipeline (demo): 2 training seeds")
    # GVF-BCQ 2.5 / 2.9 against E2E-BCQ 2.0 / 2.4: the difference is 0.5 whatever the resample
    assert "| GVF-BCQ minus E2E-BCQ, reward per second (all test runs) |" in text
    assert "0.500 [0.500, 0.500]" in text or "0.500 [0.100, 0.900]" in text
    assert "**Note.**" not in text  # the test config has no notice
    cfg.notice = "measured: 3 of 10 seeds (docs/results/x)"
    pipeline.run_pipeline(cfg)  # everything done: nothing runs again
    assert len(train.calls) == 4 and len(evals) == 5
    assert results.read_text().startswith("> **Note.** measured: 3 of 10 seeds (docs/results/x)\n\n# gvfrl")


def test_a_seed_list_of_one_keeps_its_folder_when_seeds_are_added(cfg, monkeypatch):
    """train_seeds=[cfg.seed] trains into train/seed<k> (not the flat train/ of an empty list), so
    a later train_seeds=[seed, 1] finds that seed trained and trains only the new one."""
    import gvfrl.train as train_mod

    def write_policy(c):
        Path(c.out_dir).mkdir(parents=True, exist_ok=True)
        (Path(c.out_dir) / "policy.pt").write_text(f"seed {c.seed}")
    train = Recorder(write_policy)
    monkeypatch.setattr(train_mod, "run", train)
    out, ds = Path(cfg.out), Path(cfg.out) / "dataset"
    cfg.train_seeds = [cfg.seed]
    assert pipeline._train(cfg, out, ds, "gvf_bcq", cfg.seed) == out / "train" / f"seed{cfg.seed}" / "policy.pt"
    cfg.train_seeds = [cfg.seed, 1]
    for seed in pipeline.train_seeds(cfg):
        pipeline._train(cfg, out, ds, "gvf_bcq", seed)
    assert [(Path(c.out_dir).relative_to(out).as_posix(), c.seed) for c in train.calls] == [
        (f"train/seed{cfg.seed}", cfg.seed), ("train/seed1", 1)]
    assert [e.relative_to(out).as_posix() for m, s, e in pipeline._evaluations(cfg, out) if m == "gvf_bcq"] == [
        f"eval/gvf_bcq/seed{cfg.seed}", "eval/gvf_bcq/seed1"]


def test_train_seeds_must_not_repeat(cfg):
    cfg.train_seeds = [1, 1]
    with pytest.raises(ValueError, match="repeats a seed"):
        pipeline.train_seeds(cfg)


def test_prediction_check_of_each_seed_gets_the_trained_tau(cfg, monkeypatch):
    import gvfrl.evaluation.predictions as pred_mod
    calls = []

    def fake(c, out_dir):
        calls.append(c)
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "metrics.json").write_text("{}")
    monkeypatch.setattr(pred_mod, "evaluate_predictions", fake)
    cfg.train_seeds = [0, 4]
    cfg.train_overrides = ["algo.gvf.tau_std=[0.2,0.05]", "algo.gvf.scale_cumulant=false"]
    out = Path(cfg.out)
    for seed in (0, 4, 4):  # the second call for seed 4 finds it done
        pipeline._check_predictions(cfg, out, out / f"train/seed{seed}/policy.pt", seed)
    assert [(Path(c.out_dir).relative_to(out).as_posix(), c.seed) for c in calls] == [
        ("predictions/seed0", 0), ("predictions/seed4", 4)]
    assert list(calls[0].tau_std) == [0.2, 0.05] and calls[0].scale_cumulant is False
    assert calls[1].predictor == str(out / "train/seed4/policy.pt")


def test_report_only_reports_what_exists_and_lists_the_rest(cfg, monkeypatch):
    from gvfrl.evaluation.outputs import SUMMARY_COLUMNS, write_summary_csv
    monkeypatch.setattr("gvfrl.evaluation.plots.plot_evaluation", lambda *a, **k: [])
    cfg.train_seeds = [0, 1]
    cfg.methods = ["gvf_bcq", "e2e_bcq"]
    cfg.report_only = True
    out = Path(cfg.out)
    with pytest.raises(SystemExit, match="no evaluation"):
        pipeline.run_pipeline(cfg)
    for method, seed, label in (("gvf_bcq", 0, "GVF-BCQ"), ("gvf_bcq", 1, "GVF-BCQ"), ("e2e_bcq", 0, "E2E-BCQ")):
        row = {k: 0.0 for k in SUMMARY_COLUMNS}
        row.update(run="r", experiment=f"{label}-0.4-CCW", method=label, road="oval", base_road="oval",
                   damaged=False, direction="ccw", max_speed=0.4, seed=1, reward_per_s=1.0 + seed,
                   left_lane=False, steps=10, duration_s=300.0)
        write_summary_csv(out / "eval" / method / f"seed{seed}" / "summary.csv", [row])
    text = pipeline.run_pipeline(cfg).read_text()
    assert "training seeds [0, 1]" in text
    assert text.endswith("## Not run yet\n\n- e2e_bcq (training seed 1)\n")
    assert not (out / "bags").exists() and not (out / "train").exists()  # nothing else ran


def test_the_long_experiment_composes_into_the_issue_scale():
    """+experiment=results_long: the results grid and seeds, 1 h of data, GVF 50k + BCQ 50k
    against E2E-BCQ 100k (equal budgets), bf16; every override string is a real train key."""
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        long = compose("pipeline", overrides=["+experiment=results_long"])
        base = compose("pipeline", overrides=["+experiment=results"])
        gvf = compose("train", overrides=["algo=gvf_bcq", *long.train_overrides])
        e2e = compose("train", overrides=["algo=e2e_bcq", *long.e2e_overrides])
        rare = compose("collect").test_carpet_fraction  # the rare carpet's share of all data
    per_pair = long.seconds_per_bag / (1 - rare)  # (road, direction): own carpet + the rare one
    assert per_pair * len(long.directions) * len(long.train_roads) == pytest.approx(3600.0)  # 1 h
    assert list(long.eval_roads) == list(base.eval_roads) and list(long.train_seeds) == [0, 1, 2]
    assert gvf.algo.gvf.total_updates == 50000 and gvf.algo.bcq.total_updates == 50000
    assert e2e.algo.bcq.total_updates == gvf.algo.gvf.total_updates + gvf.algo.bcq.total_updates
    assert gvf.algo.gvf.precision == gvf.algo.bcq.precision == e2e.algo.bcq.precision == "bf16"
    assert gvf.algo.gvf.light and e2e.algo.bcq.light and gvf.algo.gvf.data_passes == 1.7


@pytest.mark.parametrize("ablation,experiment,field,value,default", [
    ("results_correction_none", "results", "correction", "none", "resampling"),
    ("results_long_correction_none", "results_long", "correction", "none", "resampling"),
    ("results_tau_steer", "results", "tau_dims", [0], [0, 1]),
    ("results_long_tau_steer", "results_long", "tau_dims", [0], [0, 1])])
def test_the_gvf_variants_differ_from_their_experiment_only_in_their_field(ablation, experiment, field, value,
                                                                           default):
    """The variants add gvf_overrides to their experiment: the GVF-BCQ train config the
    pipeline composes must equal the experiment's except the variant's algo.gvf field."""
    from omegaconf import OmegaConf
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        abl = compose("pipeline", overrides=[f"+experiment={ablation}"])
        base = compose("pipeline", overrides=[f"+experiment={experiment}"])
        a = OmegaConf.to_container(compose("train", overrides=["algo=gvf_bcq", *pipeline.gvf_bcq_overrides(abl)]).algo)
        b = OmegaConf.to_container(compose("train", overrides=["algo=gvf_bcq", *base.train_overrides]).algo)
    assert a["gvf"].pop(field) == value and b["gvf"].pop(field) == default
    assert a == b
    assert list(abl.methods) == ["gvf_bcq"] and list(abl.train_seeds) == list(base.train_seeds)
    assert list(abl.eval_roads) == list(base.eval_roads) and abl.eval_seconds == base.eval_seconds


def test_results_frames_is_results_readable_with_two_frames_for_gvf_and_e2e():
    """+experiment=results_frames changes only the frames the GVF and E2E-BCQ read."""
    from omegaconf import OmegaConf
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        new = compose("pipeline", overrides=["+experiment=results_frames"])
        old = compose("pipeline", overrides=["+experiment=results_readable"])
        pairs = [[compose("train", overrides=[f"algo={algo}", *pipeline.train_overrides_of(c, algo)]).algo
                  for c in (new, old)] for algo in ("gvf_bcq", "e2e_bcq", "lowdim_bcq")]
    (gn, go), (en, eo), (ln, lo) = [tuple(OmegaConf.to_container(x) for x in p) for p in pairs]
    assert gn["gvf"].pop("frame_lags") == [0, 10] and go["gvf"].pop("frame_lags") == [0] and gn == go
    assert en["bcq"].pop("frame_lags") == [0, 10] and eo["bcq"].pop("frame_lags") == [0] and en == eo
    assert ln == lo
    a, b = OmegaConf.to_container(new), OmegaConf.to_container(old)
    for k in ("out", "gvf_overrides", "e2e_overrides"):
        a.pop(k), b.pop(k)
    assert a == b


def test_results_frames_myopic_is_results_frames_with_gamma_0_only():
    from omegaconf import OmegaConf
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        new = compose("pipeline", overrides=["+experiment=results_frames_myopic"])
        old = compose("pipeline", overrides=["+experiment=results_frames"])
        a, b = (OmegaConf.to_container(compose("train", overrides=["algo=gvf_bcq", *pipeline.gvf_bcq_overrides(c)]).algo)
                for c in (new, old))
    assert a["gvf"].pop("gammas") == [0.0] and b["gvf"].pop("gammas") == [0.0, 0.5, 0.9, 0.95] and a == b
    assert a["gvf"]["frame_lags"] == [0, 10] and list(new.methods) == ["gvf_bcq"]
    assert list(new.eval_roads) == list(old.eval_roads) and list(new.train_seeds) == list(old.train_seeds)


def test_the_prediction_check_gets_the_trained_tau(tmp_path, monkeypatch):
    """_check_predictions passes the GVF-BCQ config's tau (std and dims, gvf_overrides
    included) and cumulant scaling to the check."""
    import gvfrl.evaluation.predictions as predictions
    seen = {}
    monkeypatch.setattr(predictions, "evaluate_predictions", lambda c, out: seen.update(cfg=c, out=out))
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("pipeline", overrides=["+experiment=results_tau_steer", "train_overrides=['algo.gvf.tau_std=[0.2,0.05]']",
                                             "train_seeds=[0,1]"])
        pipeline._check_predictions(cfg, tmp_path, tmp_path / "policy.pt", 1)
    c = seen["cfg"]
    assert list(c.tau_std) == [0.2, 0.05] and list(c.tau_dims) == [0] and c.scale_cumulant is True
    assert c.seed == 1 and seen["out"] == tmp_path / "predictions" / "seed1"


def test_results_skyline_is_results_frames_with_the_roads_label_and_gvf_of_section_9():
    """+experiment=results_skyline: the same 2 h on eight roads, beta_ahead written by the
    process stage, and the GVF's cumulants / target network; nothing else differs."""
    from omegaconf import OmegaConf
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        new = compose("pipeline", overrides=["+experiment=results_skyline"])
        old = compose("pipeline", overrides=["+experiment=results_frames"])
        gn, go = (OmegaConf.to_container(compose("train", overrides=["algo=gvf_bcq", *pipeline.gvf_bcq_overrides(c)]).algo)
                  for c in (new, old))
        en, eo = (OmegaConf.to_container(compose("train", overrides=["algo=e2e_bcq", *pipeline.train_overrides_of(c, "e2e_bcq")]).algo)
                  for c in (new, old))
    assert gn["gvf"].pop("cumulants") == ["alpha", "beta_ahead"] and go["gvf"].pop("cumulants") == ["alpha", "beta"]
    assert gn["gvf"].pop("gvf_target_rate") == 0.01 and go["gvf"].pop("gvf_target_rate") == 0.0
    assert gn == go and en == eo
    seconds = lambda c: len(c.train_roads) * len(c.directions) * c.seconds_per_bag
    assert seconds(new) == seconds(old) == 2 * 3600 * 0.8          # + 20% on the test carpet
    assert set(new.train_roads) - set(old.train_roads) == {"skyline1", "skyline2"}
    assert new.beta_ahead_m == 0.5 and old.beta_ahead_m == 0.0
    a, b = OmegaConf.to_container(new), OmegaConf.to_container(old)
    assert new.check_predictions and old.check_predictions  # beta_ahead is checked at its distance
    for k in ("out", "gvf_overrides", "train_roads", "seconds_per_bag", "beta_ahead_m"):
        a.pop(k), b.pop(k)
    assert a == b


def test_the_process_stage_writes_beta_ahead_and_refuses_a_dataset_without_it(cfg, monkeypatch):
    import json
    import gvfrl.bags.build as build_mod
    out = Path(cfg.out)
    (out / "bags").mkdir(parents=True)

    def write_ds(c):
        Path(c.out).mkdir(parents=True, exist_ok=True)
        (Path(c.out) / "meta.json").write_text(json.dumps({"config": {"beta_ahead_m": c.beta_ahead_m}}))
    proc = Recorder(write_ds)
    monkeypatch.setattr(build_mod, "build_dataset", proc)
    cfg.beta_ahead_m = 0.5
    ds = pipeline._process(cfg, out, out / "bags")
    assert proc.calls[0].beta_ahead_m == 0.5
    pipeline._process(cfg, out, out / "bags")                       # built at that distance: skipped
    cfg.beta_ahead_m = 0.7
    with pytest.raises(ValueError, match=rf"beta_ahead_m = 0.5.*process out={ds} relabel=true beta_ahead_m=0.7"):
        pipeline._process(cfg, out, out / "bags")
    assert len(proc.calls) == 1
