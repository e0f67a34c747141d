"""The readability instrument (gvfrl.evaluation.readability*, python -m gvfrl.readability):
targets against hand-computed returns, the row splits, the scores, and a regressor that reads
a quantity drawn into the image (and cannot read it when the labels are shuffled)."""

import csv
import json
import math

import numpy as np
import pytest
import torch

from gvfrl.evaluation.readability import (ReadabilityData, cumulant_targets, discounted_return, fit_regressor,
                                          predict_targets, prefix_rows, readability_targets,
                                          score, split_rows, target_names)


def test_discounted_return_by_hand_two_segments():
    c = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    done = np.array([False, False, False, True, False, True])
    g, valid = discounted_return(c, done, 0.5, scale=False, tol=0.3)  # K = 2 steps
    # G_t = c[t+1] + 0.5 c[t+2] + ... inside the segment; a segment's last row has no successor
    np.testing.assert_allclose(g, [2 + 1.5 + 1.0, 3 + 2.0, 4.0, 0.0, 6.0, 0.0])
    np.testing.assert_array_equal(valid, [True, True, False, False, False, False])
    gs, _ = discounted_return(c, done, 0.5, scale=True, tol=0.3)
    np.testing.assert_allclose(gs, 0.5 * g)
    g0, v0 = discounted_return(c, done, 0.0)  # gamma 0: the next row's cumulant
    np.testing.assert_allclose(g0, [2, 3, 4, 0, 6, 0])
    np.testing.assert_array_equal(v0, ~done)


def test_discounted_return_matches_brute_force():
    rng = np.random.default_rng(3)
    c = rng.normal(size=300)
    done = rng.random(300) < 0.03
    done[-1] = False  # the last row ends a segment anyway
    g, valid = discounted_return(c, done, 0.9, scale=True, tol=1e-2)
    k = math.ceil(math.log(1e-2) / math.log(0.9))
    for t in range(300):
        acc, n, j = 0.0, 0, t
        while j < 299 and not done[j]:
            acc += 0.9 ** n * c[j + 1]
            n, j = n + 1, j + 1
        assert g[t] == pytest.approx(0.1 * acc, abs=1e-9)
        assert valid[t] == (n >= k)


def test_targets_names_and_columns():
    alpha = np.array([0.1, 0.2, 0.3, 0.4])
    beta = -alpha
    done = np.array([False, False, False, True])
    y, v, names = readability_targets(alpha, beta, done, [0.0, 0.5], scale=True, tol=0.3)
    assert names == target_names([0.0, 0.5]) == ["alpha_t", "beta_t", "alpha@0", "alpha@0.5", "beta@0", "beta@0.5"]
    np.testing.assert_allclose(y[:, 0], alpha)
    np.testing.assert_allclose(y[:, 1], beta)
    np.testing.assert_allclose(y[:3, 2], alpha[1:])  # alpha@0 = next row's alpha
    np.testing.assert_allclose(y[:, 4], -y[:, 2], atol=1e-7)
    assert v[:, :2].all() and not v[3, 2:].any()


def test_targets_of_other_cumulants_keep_their_order():
    """cumulants=[alpha, beta_ahead]: the targets are those fields' values and returns, in the
    order named (the GVF's phi order), whatever other labels the dataset holds."""
    alpha = np.array([0.1, 0.2, 0.3, 0.4])
    labels = {"alpha": alpha, "beta": -alpha, "beta_ahead": 2 * alpha}
    done = np.array([False, False, False, True])
    y, v, names = cumulant_targets(labels, done, [0.0], ["beta_ahead", "alpha"], tol=0.3)
    assert names == ["beta_ahead_t", "alpha_t", "beta_ahead@0", "alpha@0"]
    np.testing.assert_allclose(y[:, 0], 2 * alpha)
    np.testing.assert_allclose(y[:3, 2], 2 * alpha[1:])
    np.testing.assert_allclose(y[:3, 3], alpha[1:])
    y2, _, _ = readability_targets(alpha, -alpha, done, [0.0], tol=0.3)
    y3, _, _ = cumulant_targets(labels, done, [0.0], ["alpha", "beta"], tol=0.3)
    np.testing.assert_array_equal(y2, y3)
    with pytest.raises(ValueError, match="beta_far"):
        cumulant_targets(labels, done, [0.0], ["alpha", "beta_far"])


def test_a_predictor_names_its_own_cumulants(tmp_path):
    from gvfrl.evaluation.predictions import load_predictor
    from gvfrl.modules.networks import make_gvf_predictor
    net = make_gvf_predictor(60, 120, 4, light=True)
    spec = {"state_dict": net.state_dict(), "n_phi": 4, "light": True, "gammas": [0.0, 0.9],
            "cumulants": ["alpha", "beta_ahead"], "image_hw": [60, 120]}
    torch.save(spec, tmp_path / "predictor.pt")
    assert load_predictor(tmp_path / "predictor.pt").names() == ["alpha@0", "alpha@0.9", "beta_ahead@0", "beta_ahead@0.9"]
    torch.save({**spec, "cumulants": ["alpha"]}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=r"cumulants \['alpha'\] x gammas"):
        load_predictor(tmp_path / "bad.pt")
    del spec["cumulants"]  # a predictor.pt from before the field: alpha and beta
    torch.save(spec, tmp_path / "old.pt")
    assert load_predictor(tmp_path / "old.pt").names()[2:] == ["beta@0", "beta@0.9"]


def test_split_rows_holds_out_each_bags_end_with_a_gap():
    bag = np.repeat([0, 1], [20, 10])
    train, held = split_rows(bag, 0.2, gap_steps=3)
    np.testing.assert_array_equal(held, [16, 17, 18, 19, 28, 29])
    np.testing.assert_array_equal(train, [*range(0, 13), *range(20, 25)])
    with pytest.raises(ValueError, match="holdout_fraction"):
        split_rows(bag, 1.0, 0)


def test_prefix_rows_takes_the_first_share_of_each_bag():
    bag = np.repeat([0, 1], [8, 4])
    rows = np.array([*range(0, 8), *range(8, 12)])
    np.testing.assert_array_equal(prefix_rows(rows, bag, 0.25), [0, 1, 8])
    np.testing.assert_array_equal(prefix_rows(rows, bag, 1.0), rows)
    with pytest.raises(ValueError, match="fraction"):
        prefix_rows(rows, bag, 0.0)


def test_score_exact_values():
    t = np.linspace(-1, 1, 11)
    s = score(2 * t + 1, t)
    assert s["corr"] == pytest.approx(1.0) and s["rank_corr"] == pytest.approx(1.0)
    assert s["mae"] == pytest.approx(np.abs(t + 1).mean())
    s = score(t ** 3, t)  # monotone, not linear: rank 1, Pearson below 1
    assert s["rank_corr"] == pytest.approx(1.0) and s["corr"] < 0.95
    assert score(-t, t)["corr"] == pytest.approx(-1.0)
    assert score(np.zeros(11), t)["corr"] is None


def test_score_slope_and_tail_exact_values():
    # truth -1 .. 1 in 20 steps (21 rows, mean 0); the tail is the 2 rows farthest from the
    # mean: -1 and +1
    t = np.linspace(-1, 1, 21)
    s = score(0.5 * t + 0.2, t)  # shrunk by half (and shifted: the slope ignores the shift)
    assert s["slope"] == pytest.approx(0.5)
    assert s["tail_mae"] == pytest.approx((abs(-1 - (-0.3)) + abs(1 - 0.7)) / 2)
    # shortfall toward the mean: at -1 the prediction -0.3 is 0.7 short, at +1 0.7 is 0.3 short
    assert s["tail_shrink"] == pytest.approx((0.7 + 0.3) / 2)
    s = score(2.0 * t, t)  # overshooting: slope 2, negative shortfall
    assert s["slope"] == pytest.approx(2.0) and s["tail_shrink"] == pytest.approx(-1.0)
    s = score(t, t)
    assert s["slope"] == pytest.approx(1.0) and s["tail_mae"] == 0 and s["tail_shrink"] == 0
    # a skewed truth: the tail is taken about its mean, not about 0
    u = np.r_[np.zeros(18), 3.0, 3.0]
    s = score(np.r_[np.zeros(18), 2.0, 2.0], u)  # mean 0.3: the two 3.0 rows are the tail
    assert s["tail_shrink"] == pytest.approx(1.0) and s["tail_mae"] == pytest.approx(1.0)
    assert score(np.zeros(11), t[:11])["slope"] is None and score(t[:9], t[:9])["tail_mae"] is None


def _bar_images(alpha, beta, h=24, w=48):
    """Two white bars: the top one at column w/2 + alpha w/3, the bottom one at w/2 + beta w/3,
    so that the mirror image shows -alpha and -beta (the flip's premise)."""
    n = len(alpha)
    img = np.zeros((n, 1, h, w), np.uint8)
    cols = np.arange(w)
    for i in range(n):
        for band, v in ((slice(0, h // 2), alpha[i]), (slice(h // 2, h), beta[i])):
            c = (w - 1) / 2 + v * w / 3
            img[i, 0, band] = (np.clip(1.5 - np.abs(cols - c), 0, 1) * 255).astype(np.uint8)
    return img


def _bar_data(n, seed, shuffle=False):
    rng = np.random.default_rng(seed)
    alpha, beta = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    done = np.zeros(n, bool)
    done[n // 2 - 1] = done[-1] = True
    y, v, _ = readability_targets(alpha, beta, done, [0.0], tol=0.5)
    pix = _bar_images(alpha, beta)
    if shuffle:
        pix = pix[rng.permutation(n)]
    return ReadabilityData(torch.from_numpy(pix), torch.zeros(n, 1), torch.zeros(n, 2),
                           torch.from_numpy(y), torch.from_numpy(v),
                           np.array(["a"] * n, dtype=object), np.repeat([0, 1], n // 2))


@pytest.mark.parametrize("shuffle", [False, True])
def test_regressor_reads_what_the_image_shows(one_torch_thread, shuffle):
    data = _bar_data(600, seed=0, shuffle=shuffle)
    train, held = split_rows(data.bag_id, 0.25, 0)
    net, mean, std = fit_regressor(data, train, steps=250, batch_size=32, lr=2e-3, light=True,
                                   flip=True, seed=0)
    pred = predict_targets(net, mean, std, data, held)
    true = data.targets[held].numpy()
    corr_a, corr_b = score(pred[:, 0], true[:, 0])["corr"], score(pred[:, 1], true[:, 1])["corr"]
    if shuffle:  # images unrelated to the labels: nothing to read
        assert abs(corr_a) < 0.3 and abs(corr_b) < 0.3
    else:  # a sign error in the flip of the image, alpha or beta would teach both signs
        assert corr_a > 0.9 and corr_b > 0.9


def test_frames_stack_earlier_rows_within_each_segment():
    n = 7
    pix = torch.arange(n, dtype=torch.uint8).reshape(n, 1, 1, 1).expand(n, 1, 2, 2).clone()
    data = ReadabilityData(pix, torch.zeros(n, 1), torch.zeros(n, 2), torch.zeros(n, 1),
                           torch.ones(n, 1, dtype=torch.bool), np.array(["a"] * n, dtype=object),
                           np.array([0, 0, 0, 0, 1, 1, 1]))
    assert data.segment_start().tolist() == [0, 0, 0, 0, 4, 4, 4]
    f = data.frames([0, 2, 3, 4, 6], [0, 2])
    assert f.shape == (5, 2, 2, 2)
    assert f[:, 0, 0, 0].tolist() == [0, 2, 3, 4, 6]
    assert f[:, 1, 0, 0].tolist() == [0, 0, 1, 4, 4]  # 2 rows back, never before the segment
    assert torch.equal(data.frames([1, 5]), pix[[1, 5]])


@pytest.mark.parametrize("frame_lags", [[0], [0, 1]])
def test_history_reads_what_only_the_previous_frame_shows(one_torch_thread, frame_lags):
    """Frame t draws alpha_t on top and beta_{t+1} below: beta_t is in frame t - 1 only, so one
    frame cannot read it and the frame lags [0, 1] can (a lag of the wrong sign reads nothing)."""
    n = 600
    rng = np.random.default_rng(3)
    alpha, beta = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    done = np.zeros(n, bool)
    done[n // 2 - 1] = done[-1] = True
    y, v, _ = readability_targets(alpha, beta, done, [0.0], tol=0.5)
    shown = np.r_[beta[1:], 0.0]
    data = ReadabilityData(torch.from_numpy(_bar_images(alpha, shown)), torch.zeros(n, 1),
                           torch.zeros(n, 2), torch.from_numpy(y), torch.from_numpy(v),
                           np.array(["a"] * n, dtype=object), np.repeat([0, 1], n // 2))
    train, held = split_rows(data.bag_id, 0.25, 0)
    held = held[data.segment_start()[held] != held]  # a previous frame exists
    net, mean, std = fit_regressor(data, train, steps=250, batch_size=32, lr=2e-3, light=True,
                                   flip=True, seed=0, frame_lags=frame_lags)
    pred = predict_targets(net, mean, std, data, held)
    true = data.targets[held].numpy()
    corr_a, corr_b = score(pred[:, 0], true[:, 0])["corr"], score(pred[:, 1], true[:, 1])["corr"]
    assert corr_a > 0.9
    if frame_lags == [0]:
        assert abs(corr_b) < 0.3
    else:
        assert corr_b > 0.9


def test_app_writes_scores_per_road_and_scope(tmp_path):
    from hydra import compose, initialize_config_dir

    from gvfrl.data.synthetic import write_synthetic_dataset_folder
    from gvfrl.evaluation.readability_config import register_readability_config
    from gvfrl.evaluation.readability_run import CSV_COLUMNS, run_readability
    from gvfrl.readability import summary_lines

    train = write_synthetic_dataset_folder(tmp_path / "train", 300, 24, 48, n_bags=3, seed=1)
    other = write_synthetic_dataset_folder(tmp_path / "other", 60, 24, 48, n_bags=1, seed=2)
    meta = json.loads((other / "meta.json").read_text())
    meta["roads"] = [{"name": "oval"}]  # a test road of envs/jackal
    (other / "meta.json").write_text(json.dumps(meta))
    register_readability_config()
    import pathlib
    conf = str(pathlib.Path(__file__).resolve().parents[1] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose("readability", overrides=[f"dataset={train}", f"eval_datasets=[{other}]",
                                                 "steps=3", "fractions=[0.5,1]", "gammas=[0,0.5]",
                                                 "progress=false", "gap_steps=2"])
    summary = run_readability(cfg, tmp_path / "out")
    with open(tmp_path / "out" / "readability.csv") as fd:
        rows = list(csv.DictReader(fd))
    assert list(rows[0]) == CSV_COLUMNS
    assert {r["scope"] for r in rows} == {"train-heldout", "test"}
    by_scope = {}
    for r in rows:
        by_scope.setdefault(r["scope"], set()).add(r["road"])
    assert by_scope["test"] == {"all", "oval"}
    assert "all" in by_scope["train-heldout"] and len(by_scope["train-heldout"]) >= 2
    assert {r["fraction"] for r in rows} == {"0.5", "1.0"}
    assert {r["target"] for r in rows} == set(target_names([0.0, 0.5]))
    n_train = {r["fraction"]: int(r["n_train_rows"]) for r in rows}
    assert n_train["0.5"] < n_train["1.0"] == summary["rows"]["train"]
    assert (tmp_path / "out" / "readability.png").stat().st_size > 0
    assert any("test" in line for line in summary_lines(summary))
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        bad = compose("readability", overrides=[f"dataset={train}", "gammas=[1.0]"])
    with pytest.raises(ValueError, match=r"readability.gammas"):
        run_readability(bad, tmp_path / "bad")


def test_gvf_predictor_is_scored_on_the_same_rows(tmp_path):
    """A predictor.pt's phi is scored against the data's returns of the same names, on the
    same rows as the regressors: its correlation equals one computed by hand."""
    from omegaconf import OmegaConf

    from gvfrl.data.dataset import open_dataset
    from gvfrl.data.synthetic import write_synthetic_dataset_folder
    from gvfrl.evaluation.predictions import load_predictor, predict
    from gvfrl.evaluation.readability_config import ReadabilityConfig
    from gvfrl.evaluation.readability_run import run_readability
    from gvfrl.modules.networks import make_gvf_predictor

    ds = write_synthetic_dataset_folder(tmp_path / "ds", 200, 24, 48, n_bags=2, seed=4)
    torch.manual_seed(0)
    net = make_gvf_predictor(24, 48, 4, light=True)
    torch.save({"state_dict": net.state_dict(), "n_phi": 4, "light": True, "gammas": [0.0, 0.5],
                "image_hw": [24, 48]}, tmp_path / "predictor.pt")
    cfg = OmegaConf.structured(ReadabilityConfig(dataset=str(ds), gammas=[0.0, 0.9], steps=2, fractions=[1.0],
                                                 gvf_predictor=str(tmp_path / "predictor.pt"), plots=False,
                                                 progress=False, gap_steps=0, truncation_tol=0.1))
    run_readability(cfg, tmp_path / "out")
    with open(tmp_path / "out" / "readability.csv") as fd:
        gvf = [r for r in csv.DictReader(fd) if r["model"] == "gvf"]
    assert {r["target"] for r in gvf} == {"alpha@0", "beta@0"}  # 0.5 is not among the targets' gammas
    td, meta = open_dataset(ds)
    _, held = split_rows(td["bag_id"].numpy(), 0.15, 0)
    y, v, names = readability_targets(td["alpha"].numpy(), td["beta"].numpy(), td["done"].numpy(), [0.0, 0.9], tol=0.1)
    phi = predict(load_predictor(tmp_path / "predictor.pt"),
                  {"pixels": td["pixels"].numpy()[held], "speed": td["speed"].numpy()[held, None],
                   "last_action": td["last_action"].numpy()[held]})
    j = names.index("beta@0")
    m = v[held, j]
    want = np.corrcoef(phi[m, 2], y[held, j][m])[0, 1]  # phi: [alpha@0, alpha@0.5, beta@0, beta@0.5]
    got = next(r for r in gvf if r["target"] == "beta@0" and r["road"] == "all")
    assert float(got["corr"]) == pytest.approx(want, abs=1e-4) and int(got["n"]) == int(m.sum())


def test_cumulants_must_match_the_predictor_and_the_flip(tmp_path):
    """A beta_ahead predictor scored with the default cumulants is refused (its beta_ahead
    would be left out silently); a target the mirror does not negate is refused with flip=true."""
    from omegaconf import OmegaConf

    from gvfrl.evaluation import readability_run
    from gvfrl.evaluation.readability_config import ReadabilityConfig, check_readability_config
    from gvfrl.modules.networks import make_gvf_predictor
    net = make_gvf_predictor(24, 48, 2, light=True)
    torch.save({"state_dict": net.state_dict(), "n_phi": 2, "light": True, "gammas": [0.0],
                "cumulants": ["alpha", "beta_ahead"], "image_hw": [24, 48]}, tmp_path / "p.pt")
    cfg = OmegaConf.structured(ReadabilityConfig(dataset="unused", fractions=[], gvf_predictor=str(tmp_path / "p.pt"),
                                                 plots=False, progress=False))
    with pytest.raises(ValueError, match=r"cumulants=\[alpha,beta_ahead\]"):
        readability_run._score_gvf(cfg, [], ["alpha@0", "beta@0"])
    with pytest.raises(ValueError, match="flip=true negates"):
        check_readability_config(OmegaConf.structured(ReadabilityConfig(dataset="d", cumulants=["alpha", "speed"])))
    check_readability_config(OmegaConf.structured(ReadabilityConfig(dataset="d", cumulants=["alpha", "speed"], flip=False)))
