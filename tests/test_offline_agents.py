"""Offline agents (GVF-BCQ on psi, E2E-BCQ on pixels): psi table, rewards, resume, policy I/O,
and the train app's configs."""

import math

import pytest
import torch
from tensordict import TensorDict

from gvfrl.agents.offline import (BCQTrainConfig, BCQTrainer, ImageTransitions, PsiTable,
                                  jackal_reward, load_policy, make_e2e_extractor, save_policy)
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.modules.networks import make_gvf_predictor


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(120, n_bags=2, seed=3,
                                  path=tmp_path_factory.mktemp("ds") / "data")


@pytest.fixture(scope="module")
def predictor():
    torch.manual_seed(0)
    return make_gvf_predictor(60, 120, 8, light=True)


def _obs(ds, rows):
    return TensorDict({"pixels": ds["pixels"][rows], "speed": ds["speed"][rows].unsqueeze(-1),
                       "last_action": ds["last_action"][rows]}, [len(rows)])


def test_psi_table_rows_and_mirror(dataset, predictor):
    table = PsiTable(dataset, predictor, progress=False)
    assert table.psi.shape == (2 * 120, 11)
    rows = torch.tensor([0, 5, 77])
    with torch.no_grad():
        phi = predictor(_obs(dataset, rows))["phi"]
        mirrored = _obs(dataset, rows)
        mirrored["pixels"] = mirrored["pixels"].flip(-1)
        mirrored["last_action"] = mirrored["last_action"] * torch.tensor([-1.0, 1.0])
        phi_m = predictor(mirrored)["phi"]
    la = dataset["last_action"][rows]
    sp = dataset["speed"][rows].unsqueeze(-1)
    torch.testing.assert_close(table.psi[2 * rows], torch.cat([phi, la, sp], -1))
    torch.testing.assert_close(table.psi[2 * rows + 1],
                               torch.cat([phi_m, la * torch.tensor([-1.0, 1.0]), sp], -1))


def test_psi_transitions_reward_and_next(dataset, predictor):
    table = PsiTable(dataset, predictor, progress=False, generator=torch.Generator().manual_seed(1))
    b = table.sample(64)
    # recover the row and flip of each sample from its state
    for i in range(64):
        v = int((table.psi - b["psi"][i]).abs().sum(-1).argmin())
        t, f = divmod(v, 2)
        assert not bool(dataset["done"][t])
        torch.testing.assert_close(b["next", "psi"][i], table.psi[2 * (t + 1) + f])
        r = jackal_reward(dataset["speed"][t + 1], dataset["alpha"][t + 1], dataset["beta"][t + 1])
        assert b["next", "reward"][i, 0].item() == pytest.approx(r.item(), rel=1e-6)
        sign = -1.0 if f else 1.0
        assert b["action"][i, 0].item() == pytest.approx(sign * dataset["action"][t, 0].item())
    assert not b["next", "terminated"].any()


def test_jackal_reward_formula():
    r = jackal_reward(torch.tensor(0.32), torch.tensor(-0.13), torch.tensor(0.2))
    assert r.item() == pytest.approx(0.32 * (math.cos(0.2) - 0.13))


def _cfg(**kw):
    base = dict(total_updates=6, batch_size=8, hidden=32, log_every=2, checkpoint_every=3)
    base.update(kw)
    return BCQTrainConfig(**base)


def test_bcq_resume_equals_uninterrupted(dataset, predictor, tmp_path):
    def make(out):
        table = PsiTable(dataset, predictor, progress=False,
                         generator=torch.Generator().manual_seed(7))
        return BCQTrainer(_cfg(), table, table.state_dim, out_dir=out)
    full = make(tmp_path / "a")
    ref = full.train(progress=False)
    part = make(tmp_path / "b")
    part.train(3, progress=False)            # checkpoint at step 3, then "killed"
    resumed = make(tmp_path / "b")
    assert resumed.resume() and resumed.step == 3
    rest = resumed.train(progress=False)
    for x, y in zip(ref[3:], rest):
        assert x == pytest.approx(y, rel=1e-5, abs=1e-7)


def test_policy_save_load_round_trip(dataset, predictor, tmp_path):
    table = PsiTable(dataset, predictor, progress=False)
    tr = BCQTrainer(_cfg(total_updates=2), table, table.state_dim)
    tr.train(progress=False)
    save_policy(tmp_path / "p.pt", "gvf_bcq", tr, predictor, {"n_phi": 8, "light": True})
    pol = load_policy(tmp_path / "p.pt")
    from gvfrl.modules.networks import PredictiveRepresentation
    from tensordict.nn import TensorDictSequential
    ref = TensorDictSequential(PredictiveRepresentation(predictor), tr.policy()).eval()
    obs = _obs(dataset, torch.arange(5))
    torch.manual_seed(0)
    a = pol(obs.clone())["action"]
    torch.manual_seed(0)
    b = ref(obs.clone())["action"]
    torch.testing.assert_close(a, b)
    low, high = torch.tensor([-math.pi / 2, 0.1]), torch.tensor([math.pi / 2, 0.6])
    assert ((a >= low) & (a <= high)).all()


def test_e2e_policy_round_trip(dataset, tmp_path):
    sampler = ImageTransitions(dataset)
    ext = make_e2e_extractor(light=True)
    tr = BCQTrainer(_cfg(total_updates=2, light=True), sampler, ext.module.out_features,
                    feature_extractor=ext)
    tr.train(progress=False)
    save_policy(tmp_path / "e.pt", "e2e_bcq", tr)
    pol = load_policy(tmp_path / "e.pt")
    obs = _obs(dataset, torch.arange(4))
    torch.manual_seed(1)
    a = pol(obs.clone())["action"]
    torch.manual_seed(1)
    b = tr.policy().eval()(obs.clone())["action"]
    torch.testing.assert_close(a, b)


@pytest.mark.parametrize("algo", ["gvf", "gvf_bcq", "e2e_bcq", "lowdim_bcq"])
def test_train_configs_compose(algo):
    from hydra import compose
    import gvfrl.train  # noqa: F401  (registers the schemas)
    with _conf():
        cfg = compose("train", overrides=[f"algo={algo}"])
        assert cfg.algo.name == algo
        assert list(cfg.algo.gvf.gammas) == [0.0, 0.5, 0.9, 0.95]
        with pytest.raises(Exception, match="hiden"):
            compose("train", overrides=[f"algo={algo}", "algo.gvf.hiden=3"])
        with pytest.raises(Exception, match="batch_size"):
            compose("train", overrides=[f"algo={algo}", "algo.gvf.batch_size=many"])


def _conf():
    from pathlib import Path
    from hydra import initialize_config_dir
    return initialize_config_dir(str(Path(__file__).resolve().parents[1] / "conf"),
                                 version_base="1.3")


def test_hydra_sections_mirror_trainer_configs():
    """The Hydra schemas carry exactly the trainers' fields (a new field cannot be missed),
    plus unset placeholders for the renamed keys; image_hw is the dataset's, not a setting."""
    import dataclasses
    from gvfrl.agents.offline_config import GVF_RENAMED, BCQSection, GVFSection
    from gvfrl.gvf.trainer import GVFTrainConfig
    names = lambda c: {f.name for f in dataclasses.fields(c)}  # noqa: E731
    assert names(GVFSection) == names(GVFTrainConfig) - {"seed", "image_hw"} | set(GVF_RENAMED)
    assert names(BCQSection) == names(BCQTrainConfig) - {"seed"} | set(BCQTrainConfig.RENAMED)
    for sec, full in ((GVFSection(), GVFTrainConfig()), (BCQSection(), BCQTrainConfig())):
        for n in names(type(sec)) - set(GVF_RENAMED) - set(BCQTrainConfig.RENAMED):
            assert list(getattr(sec, n)) == list(getattr(full, n)) if isinstance(
                getattr(sec, n), list) else getattr(sec, n) == getattr(full, n), n


@pytest.mark.parametrize("override, new", [("algo.bcq.phi=0.1", "algo.bcq.action_flexibility"),
                                           ("algo.bcq.tau=0.01", "algo.bcq.target_update_rate"),
                                           ("algo.gvf.cumulant_names=[alpha]", "algo.gvf.cumulants")])
def test_renamed_keys_name_their_new_name(override, new):
    from hydra import compose
    import gvfrl.train  # noqa: F401  (registers the schemas: the test must not rely on another's import)
    from gvfrl.agents.offline_config import bcq_train_config, gvf_train_config
    with _conf():
        cfg = compose("train", overrides=["algo=gvf_bcq", override])
    with pytest.raises(ValueError, match=f"renamed: use {new}"):
        (bcq_train_config if ".bcq." in override else gvf_train_config)(
            getattr(cfg.algo, override.split(".")[1]), 0)