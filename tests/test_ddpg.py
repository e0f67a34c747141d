"""GVF-DDPG / DDPG baselines: update wiring, OU statistics, exact resume, configs, end to end."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from gvfrl.agents.ddpg import OnlineDDPGAgent, OnlineDDPGTrainer, train
from gvfrl.agents.ddpg_config import DDPGAlgoConfig, check_algo_config
from gvfrl.agents.ddpg_networks import psi_from_phi
from gvfrl.evaluation.torcs_plots import aggregate, load_runs, plot_lane_traces, plot_multirun
from gvfrl.agents.online import make_ou_exploration, ou_stationary_std
from gvfrl.evaluation.torcs import evaluate
from gvfrl.config import TorcsEnvConfig
from gvfrl.data.replay import TransitionReplay
from torchrl.data import Bounded

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ALGOS = ["gvf_ddpg", "gvf_ddpg_myopic", "gvf_ddpg_single", "ddpg_image", "ddpg_lowdim"]
B = 8



def tiny_algo(agent="gvf_ddpg", **kw):
    base = dict(agent=agent, name=agent, total_frames=40, warmup=12, capacity=64, batch_size=B, light=True,
                hidden=[16, 16], eval_every=0, eval_max_steps=6, eval_roads=["dirt-4"], log_every=4,
                checkpoint_every=0, target_update_rate=0.05, lr_actor=1e-3)
    base.update(kw)
    return OmegaConf.structured(DDPGAlgoConfig(**base))


def tiny_env():
    return OmegaConf.structured(TorcsEnvConfig(roads=["dirt-2", "forza"]))


def fake_transitions(n, agent: OnlineDDPGAgent, seed=0):
    """n synthetic transitions in the collector's layout (pixels uint8, speed km/h)."""
    g = torch.Generator().manual_seed(seed)

    def obs():
        d = {"pixels": torch.randint(0, 256, (n, 1, 64, 128), dtype=torch.uint8, generator=g),
             "speed": 100 * torch.rand(n, 1, generator=g),
             "last_action": 2 * torch.rand(n, 2, generator=g) - 1}
        if agent.agent == "ddpg_lowdim":
            d["lowdim"] = torch.rand(n, 2, generator=g) - 0.5
        return d

    nxt = obs()
    nxt.update(cumulant=torch.rand(n, 2, generator=g) - 0.5, reward=torch.rand(n, 1, generator=g),
               done=torch.zeros(n, 1, dtype=torch.bool), terminated=torch.zeros(n, 1, dtype=torch.bool))
    td = TensorDict({**obs(), "action": 1.8 * torch.rand(n, 2, generator=g) - 0.9, "next": TensorDict(nxt, [n])}, [n])
    if not agent.is_gvf:
        td.set("rho", torch.ones(n))
    return td


def _params(tdparams):
    return {k: v.detach().clone() for k, v in tdparams.items(True, True)}


# ----------------------------------------------------------------- wiring
@pytest.mark.parametrize("agent_name", ["gvf_ddpg", "ddpg_image", "ddpg_lowdim"])
def test_each_ddpg_loss_reaches_only_its_network(agent_name):
    torch.manual_seed(0)
    agent = OnlineDDPGAgent(tiny_algo(agent_name), 100.0)
    batch = agent.ddpg_batch(fake_transitions(B, agent))
    loss = agent.ddpg_loss
    for term, own, other in (("loss_value", loss.value_network_params, loss.actor_network_params),
                             ("loss_actor", loss.actor_network_params, loss.value_network_params)):
        agent.zero_grad(set_to_none=True)
        for p in list(own.values(True, True)) + list(other.values(True, True)):
            p.grad = None
        loss(batch.clone())[term].backward()
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in own.values(True, True)), term
        assert all(p.grad is None or p.grad.abs().sum() == 0 for p in other.values(True, True)), term
        if agent.is_gvf:
            assert all(p.grad is None for p in agent.predictor.parameters()), term
        for tp in list(loss.target_actor_network_params.values(True, True)) + list(
                loss.target_value_network_params.values(True, True)):
            assert tp.grad is None


def test_update_moves_targets_by_soft_update_and_predictor_only_by_gvf_loss():
    torch.manual_seed(0)
    agent = OnlineDDPGAgent(tiny_algo("gvf_ddpg"), 100.0)
    replay = TransitionReplay(64, importance=agent.importance(), generator=torch.Generator().manual_seed(0))
    replay.extend(fake_transitions(32, agent))
    loss, tau = agent.ddpg_loss, agent.cfg.target_update_rate
    # targets start as copies of the online networks
    for online, target in ((loss.actor_network_params, loss.target_actor_network_params),
                           (loss.value_network_params, loss.target_value_network_params)):
        for k, v in online.items(True, True):
            assert torch.equal(v, target.get(k))
    pred_before = {k: v.clone() for k, v in agent.predictor.state_dict().items()}
    agent.gvf_optim.step = lambda *a, **k: None  # the GVF loss is the only way to move the predictor
    for _ in range(3):
        old_t = {"a": _params(loss.target_actor_network_params), "v": _params(loss.target_value_network_params)}
        old_o = {"a": _params(loss.actor_network_params), "v": _params(loss.value_network_params)}
        agent.update(replay)
        for key, online, target in (("a", loss.actor_network_params, loss.target_actor_network_params),
                                    ("v", loss.value_network_params, loss.target_value_network_params)):
            moved = False
            for k, v in online.items(True, True):
                expect = (1 - tau) * old_t[key][k] + tau * v.detach()
                torch.testing.assert_close(target.get(k), expect, rtol=0, atol=1e-7)
                moved |= not torch.equal(v.detach(), old_o[key][k])
            assert moved  # the optimizers did step
    for k, v in agent.predictor.state_dict().items():
        assert torch.equal(v, pred_before[k]), k


def test_psi_layout_and_recomputed_psi_match_predictor():
    torch.manual_seed(0)
    agent = OnlineDDPGAgent(tiny_algo("gvf_ddpg"), 80.0)
    td = fake_transitions(4, agent)
    psi, psi_next = agent.compute_psi(td)
    assert psi.shape == (4, 10 + 3)
    with torch.no_grad():
        phi = agent.predictor(td.select("pixels", "speed", "last_action").clone()).get("phi")
    torch.testing.assert_close(psi[:, :10], phi)
    torch.testing.assert_close(psi[:, 10:12], td["last_action"])
    torch.testing.assert_close(psi[:, 12:], td["speed"] / 80.0)
    torch.testing.assert_close(psi_from_phi(phi, td["last_action"], td["speed"], 1 / 80.0), psi)
    assert not torch.equal(psi_next, psi)


def test_replay_rho_is_the_importance_ratio_at_write_time():
    torch.manual_seed(0)
    agent = OnlineDDPGAgent(tiny_algo("gvf_ddpg"), 100.0)
    imp = agent.importance()
    replay = TransitionReplay(64, importance=imp, generator=torch.Generator().manual_seed(0))
    td = fake_transitions(16, agent)
    expect = imp.compute_rho(td.clone())
    replay.extend(td)
    torch.testing.assert_close(replay.buffer.storage[:16]["rho"], expect)
    assert replay.rho_bar == pytest.approx(float(expect.double().mean()), rel=1e-6)


# ---------------------------------------------------------------- OU noise
def test_ou_process_matches_its_stationary_law():
    theta, sigma, dt = 1.0, 0.1, 0.01
    ou = make_ou_exploration(Bounded(-10 * torch.ones(2), 10 * torch.ones(2), (2,)), theta=theta, sigma=sigma, dt=dt)
    n = 4000
    torch.manual_seed(0)
    td = TensorDict({"action": torch.zeros(n, 2), "is_init": torch.ones(n, 1, dtype=torch.bool)}, [n])
    xs = []
    for t in range(900):
        td.set("action", torch.zeros(n, 2))
        td = ou(td)
        td.set("is_init", torch.zeros(n, 1, dtype=torch.bool))
        if t >= 700:
            xs.append(td["action"].clone())
    x = torch.stack(xs)  # (200, n, 2), ~7 relaxation times after the start at 0
    expect = ou_stationary_std(theta, sigma, dt)
    assert expect == pytest.approx(sigma / math.sqrt(theta * (2 - theta * dt)), rel=1e-12)
    assert expect == pytest.approx(sigma / math.sqrt(2 * theta), rel=3e-3)  # continuous-time value
    assert float(x.std()) == pytest.approx(expect, rel=0.02)
    lag1 = float((x[1:] * x[:-1]).mean() / (x * x).mean())
    assert lag1 == pytest.approx(1 - theta * dt, abs=2e-3)
    # is_init resets the noise: the first step from zero has std sigma * sqrt(dt)
    td.set("is_init", torch.ones(n, 1, dtype=torch.bool))
    td.set("action", torch.zeros(n, 2))
    assert float(ou(td)["action"].std()) == pytest.approx(sigma * math.sqrt(dt), rel=0.05)


# ------------------------------------------------------------------ resume
@pytest.mark.parametrize("num_envs", [1, 2])
def test_resume_equals_uninterrupted_run(tmp_path, num_envs):
    algo, env = tiny_algo("gvf_ddpg", num_envs=num_envs, frames_per_batch=num_envs), tiny_env()
    a = OnlineDDPGTrainer(algo, env, 3, tmp_path / "a")
    sa = a.train()
    a.close()
    b = OnlineDDPGTrainer(algo, env, 3, tmp_path / "b")
    b.train(max_frames=23)
    b.close()
    assert (tmp_path / "b" / "checkpoint.pt").exists()
    b2 = OnlineDDPGTrainer(algo, env, 3, tmp_path / "b")
    stop = 23 if num_envs == 1 else 24  # the first iteration boundary at or after 23 frames
    assert b2.resume() and b2.frames == stop and b2.updates == stop - 12 + num_envs
    sb = b2.train()
    b2.close()
    assert sa["frames"] == sb["frames"] == 40 and sa["updates"] == sb["updates"]
    sda, sdb = a.agent.state_dict(), b2.agent.state_dict()
    assert sda.keys() == sdb.keys()
    for k in sda:
        assert torch.equal(sda[k], sdb[k]), k
    assert (a.replay.buffer.storage[:40] == b2.replay.buffer.storage[:40]).all()
    assert sa["final_eval"] == sb["final_eval"]
    qa = (tmp_path / "a" / "ddpg" / "scalars" / "train_q_value.csv").read_text()
    qb = (tmp_path / "b" / "ddpg" / "scalars" / "train_q_value.csv").read_text()
    assert qa == qb


def test_resume_from_a_checkpoint_of_the_unbatched_env(tmp_path):
    """Checkpoints written before num_envs (GymWrapper env: one pickled env, an unbatched
    carrier) resume into the batched env of one, as the batched checkpoint does."""
    import pickle

    algo, env = tiny_algo("gvf_ddpg"), tiny_env()
    a = OnlineDDPGTrainer(algo, env, 3, tmp_path / "a")
    a.train(max_frames=15)
    a.close()
    def load(unbatched):  # a fresh copy each time: training mutates loaded optimizer/replay tensors
        st = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=False)
        if unbatched:
            st.update(carrier=st["carrier"][0], env=pickle.dumps(pickle.loads(st["env"])[0]))
        return st

    state = load(False)
    summaries, carriers = [], []
    for name, unbatched in (("b", False), ("c", True)):  # one after the other: the RNGs are global
        t = OnlineDDPGTrainer(algo, env, 3, tmp_path / name)
        t.load_state_dict(load(unbatched))
        carriers.append(t.collector._carrier.clone())
        summaries.append(t.train())
        t.close()
    assert (carriers[0] == carriers[1]).all()
    assert summaries[0]["final_eval"] == summaries[1]["final_eval"]
    wrong = dict(state, carrier=state["carrier"].expand(2).clone())
    d = OnlineDDPGTrainer(algo, env, 3, tmp_path / "d")
    with pytest.raises(ValueError, match=r"carrier has batch size \(2,\).*algo.num_envs = 1"):
        d.load_state_dict(wrong)
    d.close()


# ----------------------------------------------------------------- configs
def test_every_algo_file_and_launcher_composes():
    from hydra import compose, initialize_config_dir

    from gvfrl.train import register_configs
    register_configs()
    with initialize_config_dir(config_dir=str(__import__("pathlib").Path(__file__).parents[1] / "conf"),
                               version_base="1.3"):
        expected_gammas = {"gvf_ddpg_myopic": [0.0], "gvf_ddpg_single": [0.95]}
        for name in ALGOS:
            cfg = compose("train", overrides=[f"algo={name}", "env=torcs"])
            assert cfg.algo.name == name and cfg.env.world == "torcs"
            assert list(cfg.algo.gammas) == expected_gammas.get(name, [0.0, 0.5, 0.9, 0.95, 0.97])
            check_algo_config(cfg.algo)
            assert cfg.algo.lr_actor == 1e-6 and cfg.algo.target_update_rate == 0.001 and cfg.algo.warmup == 10_000
        with pytest.raises(Exception, match="agnt"):
            compose("train", overrides=["algo=gvf_ddpg", "env=torcs", "algo.agnt=1"])
        slurm = compose("train", overrides=["algo=gvf_ddpg", "env=torcs", "hydra/launcher=slurm"],
                        return_hydra_config=True)
        assert slurm.hydra.launcher._target_.endswith("submitit_launcher.SlurmLauncher")
        for exp in ("torcs_paper", "torcs_small"):
            cfg = compose("train", overrides=[f"+experiment={exp}"], return_hydra_config=True)
            assert cfg.hydra.launcher._target_.endswith("joblib_launcher.JoblibLauncher")
            assert set(cfg.hydra.sweeper.params.algo.split(",")) == set(ALGOS)
            assert cfg.env.world == "torcs"
        cfg = compose("train", overrides=["+experiment=torcs_results"], return_hydra_config=True)
        assert set(cfg.hydra.sweeper.params.algo.split(",")) == {"gvf_ddpg", "ddpg_image", "ddpg_lowdim"}
        assert cfg.hydra.sweeper.params.seed == "0,1,2" and cfg.hydra.launcher.n_jobs == 2
        assert (cfg.algo.num_envs, cfg.algo.frames_per_batch, cfg.algo.updates_per_frame) == (8, 8, 1)
        check_algo_config(cfg.algo)
    with pytest.raises(ValueError, match="algo.agent = 'dqn'"):
        check_algo_config(tiny_algo(agent="dqn"))
    with pytest.raises(ValueError, match="algo.warmup"):
        check_algo_config(tiny_algo(warmup=4))
    with pytest.raises(ValueError, match=r"algo.frames_per_batch = 3: must be a multiple of algo.num_envs \(2\)"):
        check_algo_config(tiny_algo(num_envs=2, frames_per_batch=3))
    with pytest.raises(ValueError, match=r"algo.tau_dims = \[0, 0\]: dims must be distinct action indices"):
        check_algo_config(tiny_algo(tau_dims=[0, 0]))


# ------------------------------------------------------------- end to end
def test_tiny_runs_write_csvs_traces_and_plots(tmp_path):
    env = tiny_env()
    multirun = tmp_path / "multirun"
    summaries = []
    for job, (agent, seed) in enumerate([("gvf_ddpg", 0), ("gvf_ddpg", 1), ("ddpg_lowdim", 0)]):
        cfg = OmegaConf.create({"algo": OmegaConf.to_container(tiny_algo(agent, total_frames=24, eval_every=12)),
                                "env": OmegaConf.to_container(env), "seed": seed,
                                "out_dir": str(multirun / str(job))})
        summaries.append(train(cfg))
        assert train(cfg) == summaries[-1]  # a finished run is not redone
    run0 = multirun / "0"
    scal = run0 / "ddpg" / "scalars"
    for name in ("train_q_value", "train_td_error_mean", "train_loss_behavior", "eval_episode_length_dirt-4",
                 "eval_mean_abs_alpha_dirt-4", "eval_speed_jerk_std_mean"):
        assert (scal / f"{name}.csv").exists(), name
    steps = [int(r[0]) for r in csv.reader(open(scal / "eval_episode_length_dirt-4.csv"))]
    assert steps == [0, 12, 24]
    assert not (multirun / "2" / "ddpg" / "scalars" / "train_loss_behavior.csv").exists()
    # the final evaluation's mean |alpha| is the mean of the written lane trace
    rows = list(csv.DictReader(open(run0 / "lane_traces.csv")))
    alpha = np.array([float(r["alpha"]) for r in rows if r["road"] == "dirt-4"])
    assert summaries[0]["final_eval"]["dirt-4"]["mean_abs_alpha"] == pytest.approx(np.abs(alpha).mean(), abs=1e-5)
    assert len(alpha) == summaries[0]["final_eval"]["dirt-4"]["episode_length"]
    # aggregation over the two seeds
    runs = load_runs(multirun)
    assert sorted(runs) == ["ddpg_lowdim", "gvf_ddpg"] and len(runs["gvf_ddpg"]) == 2
    steps, mean, std, n = aggregate(runs["gvf_ddpg"], "train_q_value")
    per_seed = []
    for job in ("0", "1"):
        d = dict((int(r[0]), float(r[1])) for r in csv.reader(open(multirun / job / "ddpg/scalars/train_q_value.csv")))
        per_seed.append([d[int(s)] for s in steps])
    np.testing.assert_allclose(mean, np.mean(per_seed, 0), rtol=1e-12)
    np.testing.assert_allclose(std, np.std(per_seed, 0), rtol=1e-12)
    files = plot_multirun(multirun, tmp_path / "plots") + plot_lane_traces(run0) + plot_lane_traces(multirun)
    pngs = [p for p in files if p.suffix == ".png"]
    assert len(pngs) >= 7  # Figs. 23-27 (5 files) + Fig. 28 twice
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "gvf_ddpg | 2" in (tmp_path / "plots" / "final_table.md").read_text()
    info = json.loads((run0 / "run_info.json").read_text())
    assert info["name"] == "gvf_ddpg" and info["seed"] == 0


def test_evaluation_is_deterministic():
    algo = tiny_algo("ddpg_image")
    torch.manual_seed(0)
    agent = OnlineDDPGAgent(algo, 100.0)
    envs = {}
    r1 = evaluate(agent.deterministic_policy(), tiny_env(), ["dirt-4"], max_steps=6, seed=5, envs=envs)
    r2 = evaluate(agent.deterministic_policy(), tiny_env(), ["dirt-4"], max_steps=6, seed=5, envs=envs)
    assert r1 == r2 and r1["dirt-4"]["episode_length"] == 6
