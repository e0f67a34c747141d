"""The oracle ceiling (algo=lowdim_bcq): BCQ on the true [alpha, beta, last action, speed].
Its state table against the dataset's labels (and their mirror), the policy file round trip,
the train app, and the closed loop's alpha and beta (the simulator's or a localized pose's)."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential

from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer, LowDimTable, load_policy, save_policy
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.modules.networks import LOWDIM_STATE_KEY, make_lowdim_state


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(80, 24, 48, n_bags=2, seed=5, path=tmp_path_factory.mktemp("ds") / "data")


def test_lowdim_table_holds_the_labels_and_their_mirror(dataset):
    table = LowDimTable(dataset, progress=False)
    assert table.states.shape == (2 * 80, 5) and table.state_key == LOWDIM_STATE_KEY
    rows = torch.tensor([0, 7, 79])
    a, b = dataset["alpha"][rows], dataset["beta"][rows]
    la, sp = dataset["last_action"][rows], dataset["speed"][rows]
    want = torch.stack([a, b, la[:, 0], la[:, 1], sp], -1)
    torch.testing.assert_close(table.states[2 * rows], want)
    torch.testing.assert_close(table.states[2 * rows + 1], want * torch.tensor([-1.0, -1.0, -1.0, 1.0, 1.0]))
    batch = table.sample(32)
    for i in range(32):  # the next state is the next row's, with the same flip
        v = int((table.states - batch[LOWDIM_STATE_KEY][i]).abs().sum(-1).argmin())
        t, f = divmod(v, 2)
        torch.testing.assert_close(batch["next", LOWDIM_STATE_KEY][i], table.states[2 * (t + 1) + f])


def _obs(ds, rows):
    return TensorDict({"pixels": ds["pixels"][rows], "speed": ds["speed"][rows].unsqueeze(-1),
                       "last_action": ds["last_action"][rows],
                       "lowdim": torch.stack([ds["alpha"][rows], ds["beta"][rows]], -1)}, [len(rows)])


def test_lowdim_policy_round_trip(dataset, tmp_path):
    table = LowDimTable(dataset, progress=False)
    tr = BCQTrainer(BCQTrainConfig(total_updates=3, batch_size=8, hidden=32, log_every=1), table,
                    table.state_dim, state_key=table.state_key)
    tr.train(progress=False)
    save_policy(tmp_path / "o.pt", "lowdim_bcq", tr, spec={"state": LOWDIM_STATE_KEY})
    pol = load_policy(tmp_path / "o.pt")
    assert "lowdim" in pol.in_keys and "pixels" not in pol.in_keys
    ref = TensorDictSequential(make_lowdim_state(), tr.policy()).eval()
    obs = _obs(dataset, torch.arange(6))
    torch.manual_seed(0)
    got = pol(obs.clone())["action"]
    torch.manual_seed(0)
    torch.testing.assert_close(got, ref(obs.clone())["action"])
    # the state it acts on is the table's: the same rows give the same lowdim_state
    torch.testing.assert_close(pol(obs.clone())[LOWDIM_STATE_KEY], table.states[2 * torch.arange(6)])


def test_train_app_writes_an_oracle_policy(tmp_path):
    from hydra import compose, initialize_config_dir
    from pathlib import Path

    import gvfrl.train as train
    from gvfrl.data.synthetic import write_synthetic_dataset_folder
    ds = write_synthetic_dataset_folder(tmp_path / "ds", 60, n_bags=2, seed=2)
    with initialize_config_dir(str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["algo=lowdim_bcq", f"dataset={ds}", f"out_dir={tmp_path / 'run'}",
                                          "algo.bcq.total_updates=2", "algo.bcq.batch_size=4",
                                          "algo.bcq.hidden=16", "progress=false", "device=cpu"])
    summary = train.run(cfg)
    st = torch.load(tmp_path / "run" / "policy.pt", weights_only=False)
    assert st["kind"] == "lowdim_bcq" and st["predictor"] is None and summary["bcq"]["updates"] == 2
    assert "gvf" not in summary  # no GVF stage


class _ShiftLeft:
    """A 'localization' that reports the pose 0.1 m to the left of the +x heading."""

    def reset(self):
        pass

    def __call__(self, pose):
        return np.asarray(pose, float) + np.array([0.0, 0.1, 0.0])


def test_lowdim_source_reads_the_sim_or_the_localized_pose():
    from gvfrl.envs.jackal import JackalLaneEnv
    from gvfrl.evaluation.policies import LowDimSource
    env = JackalLaneEnv(road="rectangle", start_s=1.0, start_offset=0.05, start_heading=0.1)
    _, info = env.reset(seed=0)
    truth = LowDimSource()
    truth.reset(env)
    np.testing.assert_allclose(truth(info), [info["alpha"], info["beta"]], rtol=1e-6)
    assert info["alpha"] == pytest.approx(0.05 / 0.38, abs=1e-3) and info["beta"] == pytest.approx(-0.1, abs=1e-3)
    shifted = LowDimSource(_ShiftLeft())  # the bottom side of the rectangle runs along +x (CCW)
    shifted.reset(env)
    got = shifted(info)
    assert got[0] - info["alpha"] == pytest.approx(0.1 / 0.38, abs=1e-3)
    assert got[1] == pytest.approx(info["beta"], abs=1e-4)


def _untrained_oracle(tmp_path):
    """An oracle policy file (random weights): what the runner feeds it is under test, not how it drives."""
    trainer = BCQTrainer(BCQTrainConfig(hidden=16, num_action_samples=2), sampler=None, state_dim=5,
                         state_key=LOWDIM_STATE_KEY)
    return save_policy(tmp_path / "policy.pt", "lowdim_bcq", trainer, spec={"state": LOWDIM_STATE_KEY})


def _record_lowdim(monkeypatch, source_cls):
    """Every ``lowdim`` a source class returns, beside the simulator's alpha and beta."""
    seen = []
    real = source_cls.__call__

    def spy(self, info, obs=None):
        out = real(self, info, obs)
        seen.append((out.copy(), info["alpha"], info["beta"]))
        return out
    monkeypatch.setattr(source_cls, "__call__", spy)
    return seen


def test_saved_oracle_drives_in_the_runner_on_the_sims_alpha_beta(tmp_path, monkeypatch):
    """The runner feeds the oracle the simulator's alpha, beta at every step."""
    from omegaconf import OmegaConf

    from gvfrl.config import JackalEnvConfig
    from gvfrl.evaluation import policies
    from gvfrl.evaluation.config import CheckpointPolicyConfig
    from gvfrl.evaluation.runner import RunSpec, run_one
    path = _untrained_oracle(tmp_path)
    seen = _record_lowdim(monkeypatch, policies.LowDimSource)
    cfg = OmegaConf.create({"env": OmegaConf.structured(JackalEnvConfig),
                            "policy": OmegaConf.structured(CheckpointPolicyConfig(path=str(path), num_samples=2)),
                            "seed": 0})
    res = run_one(cfg, RunSpec("LowDim-BCQ", "oval", "ccw", 0.25, 1.0))
    assert len(seen) == len(res.trace["t"]) > 0
    for got, a, b in seen:
        np.testing.assert_allclose(got, [a, b], rtol=1e-6)
    assert np.all(np.abs(res.trace["cmd_steer"]) <= math.pi / 2 + 1e-6)


def test_the_oracle_fed_a_predictor_steers_from_its_predictions(tmp_path, monkeypatch):
    """policy.lowdim_predictor: the runner feeds the oracle the predictor's alpha@0, beta@0 (not
    the simulator's); set beside the localization, or for a policy without lowdim, it is refused."""
    from omegaconf import OmegaConf

    from gvfrl.config import JackalEnvConfig
    from gvfrl.evaluation import policies
    from gvfrl.evaluation.config import CheckpointPolicyConfig
    from gvfrl.evaluation.runner import RunSpec, run_one
    from gvfrl.modules.networks import make_gvf_predictor
    torch.manual_seed(0)
    pred = make_gvf_predictor(60, 120, 8, light=True)
    torch.save({"state_dict": pred.state_dict(), "n_phi": 8, "gammas": [0.0, 0.5, 0.9, 0.95], "light": True,
                "image_hw": [60, 120]}, tmp_path / "predictor.pt")
    pcfg = CheckpointPolicyConfig(path=str(_untrained_oracle(tmp_path)), num_samples=2,
                                  lowdim_predictor=str(tmp_path / "predictor.pt"))
    cfg = OmegaConf.create({"env": OmegaConf.structured(JackalEnvConfig), "policy": OmegaConf.structured(pcfg),
                            "seed": 0})
    seen = _record_lowdim(monkeypatch, policies.PredictedLowDim)
    run_one(cfg, RunSpec("LowDim-BCQ", "oval", "ccw", 0.25, 0.5))
    assert seen and all(np.abs(got - [a, b]).max() > 1e-3 for got, a, b in seen)  # not the truth
    both = OmegaConf.merge(cfg, {"policy": {"localization": {"enabled": True}}})
    with pytest.raises(ValueError, match="choose one"):
        run_one(both, RunSpec("LowDim-BCQ", "oval", "ccw", 0.25, 0.5))


def test_the_oracle_fed_one_predicted_label_keeps_the_other_true(tmp_path, monkeypatch):
    """policy.lowdim_predicted=[alpha]: the oracle's alpha is the predictor's alpha@0 and its beta
    the simulator's, at every step ([beta]: the other way round); a label the oracle does not
    read, or the option without a predictor, is refused."""
    from omegaconf import OmegaConf

    from gvfrl.config import JackalEnvConfig
    from gvfrl.evaluation import policies
    from gvfrl.evaluation.config import CheckpointPolicyConfig
    from gvfrl.evaluation.runner import RunSpec, run_one
    from gvfrl.modules.networks import make_gvf_predictor
    torch.manual_seed(0)
    pred = make_gvf_predictor(60, 120, 8, light=True)
    torch.save({"state_dict": pred.state_dict(), "n_phi": 8, "gammas": [0.0, 0.5, 0.9, 0.95], "light": True,
                "image_hw": [60, 120]}, tmp_path / "predictor.pt")
    oracle = str(_untrained_oracle(tmp_path))
    seen = _record_lowdim(monkeypatch, policies.MixedLowDim)
    for part, true_col in ((["alpha"], 1), (["beta"], 0)):
        seen.clear()
        pcfg = CheckpointPolicyConfig(path=oracle, num_samples=2, lowdim_predictor=str(tmp_path / "predictor.pt"),
                                      lowdim_predicted=part)
        cfg = OmegaConf.create({"env": OmegaConf.structured(JackalEnvConfig), "policy": OmegaConf.structured(pcfg),
                                "seed": 0})
        run_one(cfg, RunSpec("LowDim-BCQ", "oval", "ccw", 0.25, 0.5))
        assert seen
        for got, a, b in seen:
            truth = [a, b]
            assert got[true_col] == pytest.approx(truth[true_col], abs=1e-6)           # the simulator's
            assert abs(got[1 - true_col] - truth[1 - true_col]) > 1e-3                  # the prediction's
    for bad, match in ((["beta_ahead"], "lowdim_predicted"), ([], "lowdim_predicted")):
        pcfg = CheckpointPolicyConfig(path=oracle, lowdim_predictor=str(tmp_path / "predictor.pt"),
                                      lowdim_predicted=bad)
        cfg = OmegaConf.create({"env": OmegaConf.structured(JackalEnvConfig), "policy": OmegaConf.structured(pcfg),
                                "seed": 0})
        with pytest.raises(ValueError, match=match):
            run_one(cfg, RunSpec("LowDim-BCQ", "oval", "ccw", 0.25, 0.5))
    pcfg = CheckpointPolicyConfig(path=oracle, lowdim_predicted=["alpha"])
    cfg = OmegaConf.create({"env": OmegaConf.structured(JackalEnvConfig), "policy": OmegaConf.structured(pcfg),
                            "seed": 0})
    with pytest.raises(ValueError, match="needs policy.lowdim_predictor"):
        run_one(cfg, RunSpec("LowDim-BCQ", "oval", "ccw", 0.25, 0.5))


def test_pipeline_trains_the_oracle_with_the_bcq_budget_of_gvf_bcq(tmp_path):
    from hydra import compose, initialize_config_dir
    from pathlib import Path

    import gvfrl.pipeline as pipeline
    pipeline._register()
    with initialize_config_dir(str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        cfg = compose("pipeline", overrides=[f"out={tmp_path}", "methods=[gvf_bcq,lowdim_bcq,e2e_bcq]",
                                             "train_seeds=[0,1]", "gvf_overrides=['algo.gvf.correction=none']"])
    assert pipeline.train_overrides_of(cfg, "lowdim_bcq") == list(cfg.train_overrides)
    assert pipeline.train_overrides_of(cfg, "gvf_bcq")[-1] == "algo.gvf.correction=none"
    jobs = pipeline._evaluations(cfg, tmp_path)
    assert [(m, s) for m, s, _ in jobs if m == "lowdim_bcq"] == [("lowdim_bcq", 0), ("lowdim_bcq", 1)]
    assert pipeline.TRAIN_DIRS["lowdim_bcq"] == "train_lowdim"


def test_an_oracle_on_beta_ahead_reads_that_column_and_its_mirror(dataset):
    """algo.lowdim_keys=[alpha, beta_ahead]: the table's second entry is the dataset's
    beta_ahead (negated on mirrored rows), not beta; a field the mirror does not negate or the
    dataset lacks is refused."""
    ds = dataset.clone()
    ds.set("beta_ahead", torch.linspace(-1.0, 1.0, 80))
    table = LowDimTable(ds, progress=False, lowdim_keys=["alpha", "beta_ahead"])
    rows = torch.tensor([0, 40, 79])
    torch.testing.assert_close(table.states[2 * rows][:, 1], ds["beta_ahead"][rows])
    torch.testing.assert_close(table.states[2 * rows + 1][:, 1], -ds["beta_ahead"][rows])
    torch.testing.assert_close(table.states[2 * rows][:, 0], ds["alpha"][rows])
    with pytest.raises(ValueError, match="lowdim_keys"):
        LowDimTable(dataset, progress=False, lowdim_keys=["alpha", "beta_ahead"])  # not in this dataset
    with pytest.raises(ValueError, match="lowdim_keys"):
        LowDimTable(ds, progress=False, lowdim_keys=["alpha", "speed"])


def test_lowdim_source_computes_beta_ahead_in_closed_loop():
    """On the circle (R = 1.6 m), on the centre line facing along it: beta_ahead at 0.5 m is
    0.5 / 1.6 rad to the inside of the turn (left CCW, right CW); with a localization, both
    labels come from the localized pose."""
    from gvfrl.envs.jackal import JackalLaneEnv
    from gvfrl.evaluation.policies import LowDimSource
    for direction, sign in (("ccw", 1.0), ("cw", -1.0)):
        env = JackalLaneEnv(road="circle", direction=direction, start_s=1.0, start_offset=0.0, start_heading=0.0)
        _, info = env.reset(seed=0)
        src = LowDimSource(keys=("alpha", "beta_ahead"), beta_ahead_m=0.5)
        src.reset(env)
        got = src(info)
        assert got[0] == pytest.approx(info["alpha"], abs=1e-6)
        assert got[1] == pytest.approx(sign * 0.5 / 1.6, abs=0.01), direction
    shifted = LowDimSource(_ShiftLeft(), keys=("alpha", "beta_ahead"), beta_ahead_m=0.5)
    shifted.reset(env)  # the CW circle: the localized pose's own projection and yaw
    pose = _ShiftLeft()(info["pose"])
    q = env.road.query(pose[None, :2], pose[None, 2])
    from gvfrl.bags.labels import beta_ahead
    want = [q.alpha[0], beta_ahead(env.road, q.s, [pose[2]], 0.5)[0]]
    np.testing.assert_allclose(shifted(info), want, rtol=1e-6, atol=1e-7)
    assert abs(want[0] - info["alpha"]) > 0.01  # the shift is seen
    with pytest.raises(ValueError, match="distance"):
        LowDimSource(keys=("alpha", "beta_ahead"))


def test_mixed_lowdim_keeps_the_true_beta_ahead_beside_a_predicted_alpha():
    """MixedLowDim on an oracle of [alpha, beta_ahead]: the predicted column comes from the
    predictor, the other is the simulator's beta_ahead on the road in the driving direction
    (0.5 / 1.6 rad to the inside of the circle's turn, both ways round); both are reset."""
    from gvfrl.envs.jackal import JackalLaneEnv
    from gvfrl.evaluation.policies import LowDimSource, MixedLowDim

    class Fixed:  # a predictor's stand-in: always 0.25 for both labels
        resets = 0

        def reset(self, env):
            Fixed.resets += 1

        def __call__(self, info, obs=None):
            return np.array([0.25, 0.25], np.float32)

    for direction, sign in (("ccw", 1.0), ("cw", -1.0)):
        env = JackalLaneEnv(road="circle", direction=direction, start_s=1.0, start_offset=0.0, start_heading=0.0)
        _, info = env.reset(seed=0)
        mixed = MixedLowDim(Fixed(), LowDimSource(keys=("alpha", "beta_ahead"), beta_ahead_m=0.5), [True, False])
        mixed.reset(env)
        got = mixed(info, obs={})
        assert got[0] == pytest.approx(0.25) and got[1] == pytest.approx(sign * 0.5 / 1.6, abs=0.01), direction
        other = MixedLowDim(Fixed(), LowDimSource(keys=("alpha", "beta_ahead"), beta_ahead_m=0.5), [False, True])
        other.reset(env)
        assert other(info, obs={}) == pytest.approx([info["alpha"], 0.25], abs=1e-6)
    assert Fixed.resets == 4
