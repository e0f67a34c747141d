"""Frame lags (gvfrl.data.frames): the frames a network reads, stacked as channels, the same in
the dataset's gather, the psi table, a saved policy and closed loop."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer, ImageTransitions, PsiTable, load_policy, save_policy
from gvfrl.data import OfflineReplay
from gvfrl.data.frames import FrameStack, check_frame_lags, lagged_rows, segment_starts
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.modules.networks import make_gvf_predictor

N, H, W = 40, 6, 10
LAGS = (0, 2)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(N, H, W, n_bags=4, seed=0, path=tmp_path_factory.mktemp("ds") / "data")


def test_lagged_rows_and_frame_stack_by_hand():
    done = np.array([0, 0, 0, 1, 0, 0, 1], bool)
    starts = segment_starts(done)
    assert starts.tolist() == [0, 0, 0, 0, 4, 4, 4]
    assert lagged_rows(np.array([0, 2, 3, 4, 6]), LAGS, starts).tolist() == [[0, 0], [2, 0], [3, 1], [4, 4], [6, 4]]
    stack = FrameStack(LAGS)
    out = [stack.push(np.full((1, 2, 2), i, np.uint8))[:, 0, 0].tolist() for i in range(5)]
    assert out == [[0, 0], [1, 0], [2, 0], [3, 1], [4, 2]]
    stack.reset()  # a new run starts from its own first frame
    assert stack.push(np.full((1, 2, 2), 9, np.uint8))[:, 0, 0].tolist() == [9, 9]
    # the stream form and the row form agree on one segment
    assert lagged_rows(np.arange(5), LAGS, np.zeros(5, np.int64)).tolist() == out
    for bad in ([], [0, 0], [-1], [0.5]):
        with pytest.raises(ValueError, match="where"):
            check_frame_lags(bad, "where")


def _stacked(dataset, rows, lags=LAGS):
    starts = segment_starts(dataset["done"].numpy())
    idx = lagged_rows(np.asarray(rows), lags, starts)
    pix = dataset["pixels"]
    return torch.cat([pix[torch.from_numpy(idx[:, k])] for k in range(len(lags))], 1)


@pytest.mark.parametrize("with_next", [True, False])
def test_gather_stacks_earlier_rows_of_the_segment_and_mirrors_all(dataset, with_next):
    replay = OfflineReplay(dataset, 100, flip=True, frame_lags=LAGS)
    rows = replay.transition_rows()
    assert (segment_starts(dataset["done"].numpy())[rows.numpy()] == rows.numpy()).any()  # segment starts included
    for f in (False, True):
        td = replay.gather(replay.virtual_index(rows, f), with_next=with_next)
        want = _stacked(dataset, rows)
        assert td["pixels"].shape == (len(rows), 2, H, W)
        assert torch.equal(td["pixels"], want.flip(-1) if f else want)
        if with_next:
            nxt = _stacked(dataset, rows + 1)
            assert torch.equal(td["next", "pixels"], nxt.flip(-1) if f else nxt)
    one = OfflineReplay(dataset, 100, flip=True)  # the default is the row's own frame
    assert torch.equal(one.gather(one.virtual_index(rows))["pixels"], dataset["pixels"][rows])


def test_psi_table_reads_the_predictors_frames(dataset):
    torch.manual_seed(0)
    predictor = make_gvf_predictor(H, W, 8, light=True, in_channels=2)
    table = PsiTable(dataset, predictor, progress=False, frame_lags=LAGS)
    rows = torch.tensor([0, 1, 10, 11, 25])  # 10 starts a bag
    obs = TensorDict({"pixels": _stacked(dataset, rows), "speed": dataset["speed"][rows].unsqueeze(-1),
                      "last_action": dataset["last_action"][rows]}, [len(rows)])
    with torch.no_grad():
        phi = predictor(obs)["phi"]
    torch.testing.assert_close(table.psi[2 * rows][:, :8], phi)


def _gvf_policy(dataset, tmp_path):
    torch.manual_seed(0)
    predictor = make_gvf_predictor(H, W, 8, light=True, in_channels=2)
    table = PsiTable(dataset, predictor, progress=False, frame_lags=LAGS)
    tr = BCQTrainer(BCQTrainConfig(total_updates=2, batch_size=8, hidden=16, log_every=1), table, table.state_dim)
    tr.train(progress=False)
    path = save_policy(tmp_path / "p.pt", "gvf_bcq", tr, predictor,
                       {"n_phi": 8, "light": True, "image_hw": [H, W], "frame_lags": list(LAGS),
                        "gammas": [0.0, 0.5, 0.9, 0.95]})
    return path, predictor, tr


def test_saved_policy_carries_its_frames_into_closed_loop(dataset, tmp_path):
    from gvfrl.evaluation.policies import TensorDictPolicy
    path, predictor, _ = _gvf_policy(dataset, tmp_path)
    pol = load_policy(path)
    assert pol.frame_lags == LAGS
    seen = []

    def module(td):  # records what closed loop feeds the policy
        seen.append(td["pixels"][0, :, 0, 0].tolist())
        return pol(td)

    module.frame_lags = pol.frame_lags
    driver = TensorDictPolicy(module)
    for run in range(2):
        driver.reset(None)
        for i in range(4):
            frame = np.full((1, H, W), 10 * run + i, np.uint8)
            a = driver.act({"pixels": frame, "speed": np.float32(0.3), "last_action": np.zeros(2, np.float32)}, {})
            assert a.shape == (2,)
    assert seen == [[0, 0], [1, 0], [2, 0], [3, 1], [10, 10], [11, 10], [12, 10], [13, 11]]


def test_loaded_predictor_and_lap_frames(dataset, tmp_path):
    from gvfrl.evaluation.predictions import load_predictor
    path, predictor, _ = _gvf_policy(dataset, tmp_path)
    loaded = load_predictor(path)
    assert loaded.frame_lags == LAGS
    obs = TensorDict({"pixels": _stacked(dataset, [3, 4]), "speed": torch.ones(2, 1), "last_action": torch.zeros(2, 2)}, [2])
    torch.testing.assert_close(loaded.module(obs.clone())["phi"], predictor(obs.clone())["phi"])


def test_e2e_bcq_stacks_its_frames(dataset, tmp_path):
    from gvfrl.agents.offline import make_e2e_extractor
    sampler = ImageTransitions(dataset, frame_lags=LAGS)
    assert sampler.sample(4)["pixels"].shape == (4, 2, H, W)
    ext = make_e2e_extractor(H, W, light=True, in_channels=2)
    tr = BCQTrainer(BCQTrainConfig(total_updates=2, batch_size=4, hidden=16, light=True, frame_lags=list(LAGS)),
                    sampler, ext.module.out_features, feature_extractor=ext)
    tr.train(progress=False)
    save_policy(tmp_path / "e.pt", "e2e_bcq", tr, spec={"image_hw": [H, W]})
    pol = load_policy(tmp_path / "e.pt")
    assert pol.frame_lags == LAGS
    obs = TensorDict({"pixels": _stacked(dataset, [5, 6]), "speed": torch.ones(2, 1), "last_action": torch.zeros(2, 2)}, [2])
    torch.manual_seed(1)
    a = pol(obs.clone())["action"]
    torch.manual_seed(1)
    torch.testing.assert_close(a, tr.policy().eval()(obs.clone())["action"])


def test_gvf_trainer_learns_on_stacked_frames_and_bad_settings_are_named(dataset, tmp_path):
    from gvfrl.gvf.trainer import GVFTrainConfig, GVFTrainer
    cfg = GVFTrainConfig(capacity=64, warmup=16, batch_size=8, total_updates=3, light=True, push_chunk=8,
                         image_hw=(H, W), frame_lags=[0, 3], log_every=1, checkpoint_every=0)
    tr = GVFTrainer.offline(cfg, dataset)
    tr.train(progress=False)
    assert tr.step == 3
    assert tr.predictor.module.encoder.conv[0].in_channels == 2
    assert tr.replay.sample(4)["pixels"].shape == (4, 2, H, W)
    with pytest.raises(ValueError, match="GVFTrainConfig.frame_lags"):
        GVFTrainConfig(frame_lags=[0, 0])
    with pytest.raises(ValueError, match="storage=host"):
        from gvfrl.data.device_replay import DeviceOfflineReplay
        DeviceOfflineReplay(dataset, 16, frame_lags=[0, 1])


def test_prediction_check_laps_stack_the_frames_of_the_run():
    from gvfrl.config import JackalEnvConfig, make_env_from_config
    from gvfrl.evaluation.prediction_config import BehaviorConfig
    from gvfrl.evaluation.predictions import sample_lap

    def lap(lags):
        env = make_env_from_config(JackalEnvConfig(), road="oval", direction="ccw", time_limit=10.0,
                                   random_start=False)
        out = sample_lap(env, BehaviorConfig(), seed=4, duration_s=1.0, warmup_s=0.0, every_s=0.1, frame_lags=lags)
        env.close()
        return out.obs["pixels"]

    one, two = lap((0,)), lap((0, 3))
    assert two.shape == (len(one), 2, *one.shape[-2:])
    np.testing.assert_array_equal(two[:, 0], one[:, 0])
    np.testing.assert_array_equal(two[:, 1], one[np.maximum(np.arange(len(one)) - 3, 0), 0])


def test_the_oracle_fed_predictions_reads_alpha0_beta0_of_the_stacked_frames(dataset, tmp_path):
    from gvfrl.evaluation.policies import PredictedLowDim
    from gvfrl.evaluation.predictions import load_predictor
    path, predictor, _ = _gvf_policy(dataset, tmp_path)
    src = PredictedLowDim(load_predictor(path))
    src.reset(None)
    frames = dataset["pixels"][:4].numpy()
    for t in range(4):
        obs = {"pixels": frames[t], "speed": np.float32(0.3), "last_action": np.array([0.1, 0.3], np.float32)}
        got = src({}, obs)
        td = TensorDict({"pixels": torch.from_numpy(np.concatenate([frames[t], frames[max(t - 2, 0)]]))[None],
                         "speed": torch.tensor([[0.3]]), "last_action": torch.tensor([[0.1, 0.3]])}, [1])
        with torch.no_grad():
            phi = predictor(td)["phi"][0]
        np.testing.assert_allclose(got, phi[[0, 4]].numpy(), rtol=1e-5, atol=1e-6)  # alpha@0, beta@0
    import dataclasses
    no_zero = dataclasses.replace(load_predictor(path), gammas=[0.5, 0.9, 0.95, 0.97])
    with pytest.raises(ValueError, match="needs gamma 0"):
        PredictedLowDim(no_zero)
