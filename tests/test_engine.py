"""The training engine (gvfrl.training): devices, seeding, the NaN stop of every learner,
checkpoints across devices, compiled-vs-eager parity, and the train app's kill + resume."""

from __future__ import annotations

import functools
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from gvfrl.agents.offline import BCQTrainConfig, BCQTrainer
from gvfrl.data.synthetic import make_synthetic_dataset
from gvfrl.gvf import GVFLearner, GVFTrainConfig, GVFTrainer
from gvfrl.training import NonFiniteLossError, RunLoop, resolve_device, seed_everything
from gvfrl.training.checkpoint import load_checkpoint, rng_state, set_rng_state
from gvfrl.training.loop import crossed

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CUDA = torch.cuda.is_available()
H, W = 12, 24


class PsiSource:
    """Random psi transitions with a checkpointable generator (a BCQ sampler)."""

    def __init__(self, seed=0, nan_reward=False):
        self.generator = torch.Generator().manual_seed(seed)
        self.nan_reward = nan_reward

    def sample(self, b):
        g = self.generator
        z = torch.zeros(b, 1, dtype=torch.bool)
        reward = torch.randn(b, 1, generator=g)
        if self.nan_reward:
            reward[0] = float("nan")
        return TensorDict({"psi": torch.randn(b, 11, generator=g), "action": torch.rand(b, 2, generator=g) * 0.4 + 0.1,
                           "next": {"psi": torch.randn(b, 11, generator=g), "reward": reward, "done": z,
                                    "terminated": z}}, [b])


def bcq_cfg(**kw):
    base = dict(total_updates=6, batch_size=16, hidden=32, log_every=2, checkpoint_every=0, seed=5)
    base.update(kw)
    return BCQTrainConfig(**base)


def gvf_cfg(**kw):
    base = dict(capacity=96, warmup=48, batch_size=16, total_updates=4, light=True, image_hw=(H, W), push_chunk=8,
                push_per_update=2, log_every=2, checkpoint_every=0, seed=7, lr_gvf=1e-3, lr_behavior=1e-3)
    base.update(kw)
    return GVFTrainConfig(**base)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_synthetic_dataset(40, H, W, n_bags=3, seed=1, path=tmp_path_factory.mktemp("ds") / "data")


def flat_params(module):
    return torch.cat([p.detach().flatten().cpu() for p in module.parameters()])


# ------------------------------------------------------------------ devices
def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cuda" if CUDA else "cpu")
    with pytest.raises(ValueError, match="device='tpu'.*auto \\| cpu \\| cuda"):
        resolve_device("tpu")
    if not CUDA:
        with pytest.raises(ValueError, match="CUDA is not available.*device=cpu"):
            resolve_device("cuda:0")


def test_crossed_counts_multiples_in_the_interval():
    assert [n for n in range(1, 13) if crossed(n - 1, n, 4)] == [4, 8, 12]
    assert crossed(3, 9, 4) and not crossed(4, 7, 4) and not crossed(0, 100, 0)


def test_cudagraphs_need_cuda():
    if CUDA:
        pytest.skip("CUDA present: the graphed path is tested below")
    with pytest.raises(ValueError, match="cudagraphs=true needs a CUDA device"):
        BCQTrainer(bcq_cfg(), PsiSource(), 11, cudagraphs=True)


# ------------------------------------------------------------------ seeding
def test_bcq_seeds_every_rng():
    """BCQTrainer seeds python, numpy and torch (it used to seed torch only): whatever the
    global RNGs were before, construction and training are the same."""
    def run(pre_seed):
        random.seed(pre_seed), np.random.seed(pre_seed), torch.manual_seed(pre_seed)
        tr = BCQTrainer(bcq_cfg(), PsiSource(), 11)
        after = (random.random(), np.random.rand(), torch.rand(1).item())
        return after, flat_params(tr.loss), tr.train()

    (after_a, params_a, trace_a), (after_b, params_b, trace_b) = run(1), run(2)
    assert after_a == after_b
    assert torch.equal(params_a, params_b)
    assert trace_a == trace_b


def test_rng_state_round_trip():
    seed_everything(3)
    state = rng_state()
    first = (random.random(), np.random.rand(), torch.rand(2))
    set_rng_state(state)
    again = (random.random(), np.random.rand(), torch.rand(2))
    assert first[:2] == again[:2] and torch.equal(first[2], again[2])


# ------------------------------------------------------------------ NaN stops
def test_bcq_nonfinite_stop_names_the_term(tmp_path):
    tr = BCQTrainer(bcq_cfg(), PsiSource(nan_reward=True), 11, out_dir=tmp_path)
    with pytest.raises(NonFiniteLossError, match=r"'loss_qvalue' is nan at step 0"):
        tr.train()
    assert (tmp_path / "nonfinite_step0.pt").exists()


def test_ddpg_nonfinite_stop_names_the_term(tmp_path):
    """DDPG had no NaN guard: a non-finite reward now stops the run with the term's name."""
    from gvfrl.agents.ddpg_trainer import OnlineDDPGTrainer
    from gvfrl.agents.ddpg_config import DDPGAlgoConfig
    from gvfrl.config import TorcsEnvConfig
    algo = OmegaConf.structured(DDPGAlgoConfig(agent="ddpg_lowdim", name="ddpg_lowdim", total_frames=30, warmup=12,
                                               capacity=64, batch_size=8, light=True, hidden=[16, 16], eval_every=0,
                                               eval_max_steps=4, eval_roads=["dirt-4"], log_every=4,
                                               checkpoint_every=0))
    tr = OnlineDDPGTrainer(algo, OmegaConf.structured(TorcsEnvConfig(roads=["dirt-2"])), 0, tmp_path)
    push = tr._push

    def poisoned(data):
        data.get("next").get("reward").fill_(float("nan"))
        push(data)

    tr._push = poisoned
    try:
        with pytest.raises(NonFiniteLossError, match=r"'loss_value' is nan at frame 11"):
            tr.train()
    finally:
        tr.close()
    assert (tmp_path / "nonfinite_step11.pt").exists()  # the counter before the failing step


# ------------------------------------------------------------ checkpoints
def test_checkpoint_loads_on_the_cpu_whatever_wrote_it(tmp_path, dataset):
    """A checkpoint is read with map_location="cpu" and each model copies it to its device."""
    a = GVFTrainer.offline(gvf_cfg(), dataset, out_dir=tmp_path / "a")
    a.train()
    state = load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    for value in state["gvf_loss"].values():
        assert value.device.type == "cpu"
    dev = "cuda" if CUDA else "cpu"
    b = GVFTrainer.offline(gvf_cfg(), dataset, out_dir=tmp_path / "a", device=dev)
    assert b.resume() and b.step == 4
    assert torch.equal(flat_params(b.gvf_loss), flat_params(a.gvf_loss))
    assert next(b.predictor.parameters()).device.type == dev
    if CUDA:  # and back: written on CUDA, loaded on the CPU
        b.save_checkpoint("from_cuda.pt")
        c = GVFTrainer.offline(gvf_cfg(), dataset, device="cpu")
        c.resume(tmp_path / "a" / "from_cuda.pt")
        assert torch.equal(flat_params(c.gvf_loss), flat_params(b.gvf_loss))


def test_the_gvf_learner_is_shared_by_offline_and_online():
    from gvfrl.agents.ddpg import OnlineDDPGAgent
    from gvfrl.agents.ddpg_config import DDPGAlgoConfig
    from gvfrl.gvf.learner import LEARNER_FIELDS
    agent = OnlineDDPGAgent(OmegaConf.structured(DDPGAlgoConfig(light=True, hidden=[8])), 100.0)
    assert isinstance(agent.gvf, GVFLearner) and agent.gvf_loss is agent.gvf.gvf_loss
    online = set(DDPGAlgoConfig.__dataclass_fields__)
    offline = set(GVFTrainConfig.__dataclass_fields__)
    assert set(LEARNER_FIELDS) <= online and set(LEARNER_FIELDS) <= offline


# ---------------------------------------------------------- compiled update
def _compiled_pair(make, steps):
    import torch._inductor.config as inductor_config
    old = inductor_config.fallback_random
    inductor_config.fallback_random = True  # the same random draws as eager
    try:
        eager = make(False)
        eager.train(steps)
        compiled = make(True)
        compiled.train(steps)
    finally:
        inductor_config.fallback_random = old
        torch._dynamo.reset()
    return eager, compiled


@pytest.mark.slow
def test_compiled_bcq_update_matches_eager(monkeypatch):
    """torch.compile of the BCQ update step gives the eager parameters after several steps.

    On the CPU the step is compiled with the ``aot_eager`` backend: dynamo's trace, its guards
    and AOT autograd's joint graph (where our code could go wrong under compile: Python state
    frozen into the graph, a graph break that drops an in-place update) without inductor's C++
    code generation, which took 3/4 of the suite's slowest test and is PyTorch's to test. The
    CUDA test below compiles with inductor."""
    real_compile = torch.compile
    monkeypatch.setattr(torch, "compile", functools.partial(real_compile, backend="aot_eager"))
    eager, compiled = _compiled_pair(lambda c: BCQTrainer(bcq_cfg(total_updates=4), PsiSource(), 11, compile=c), 4)
    torch.testing.assert_close(flat_params(compiled.loss), flat_params(eager.loss), rtol=1e-4, atol=1e-5)
    assert not torch.equal(flat_params(eager.loss), flat_params(BCQTrainer(bcq_cfg(), PsiSource(), 11).loss))


@pytest.mark.skipif(not CUDA, reason="CUDA graphs need a CUDA device")
def test_cudagraph_bcq_update_matches_eager():
    def make(graphed):
        return BCQTrainer(bcq_cfg(total_updates=12), PsiSource(), 11, device="cuda", compile=graphed,
                          cudagraphs=graphed)
    eager, graphed = _compiled_pair(make, 12)
    torch.testing.assert_close(flat_params(graphed.loss), flat_params(eager.loss), rtol=1e-3, atol=1e-4)


# ------------------------------------------------------- the train app, killed
def _train_cmd(out, data, total):
    return [sys.executable, "-m", "gvfrl.train", "algo=gvf", f"dataset={data}", f"out_dir={out}",
            "progress=false", "device=cpu", f"algo.gvf.total_updates={total}", "algo.gvf.capacity=96",
            "algo.gvf.warmup=48", "algo.gvf.batch_size=16", "algo.gvf.light=true", "algo.gvf.push_chunk=8",
            "algo.gvf.log_every=2", "algo.gvf.checkpoint_every=4", "hydra.run.dir=" + str(out)]


@pytest.mark.slow
def test_train_app_resumes_after_kill_9_with_byte_equal_logs(tmp_path):
    """A real SIGKILL of ``python -m gvfrl.train algo=gvf`` after a checkpoint, then the same
    command: the model and every CSV file are byte-equal to an uninterrupted run's."""
    from gvfrl.data.synthetic import write_synthetic_dataset_folder
    data = write_synthetic_dataset_folder(tmp_path / "ds", 60, H, W, seed=2)
    # killed at the first checkpoint from update 40 on; the 120 updates after it (30
    # checkpoints, seconds) leave the 50 ms poll ample time to kill it before it ends
    TOTAL = 160
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1"}
    full = tmp_path / "full"
    subprocess.run(_train_cmd(full, data, TOTAL), check=True, env=env, capture_output=True, timeout=300)
    run = tmp_path / "run"
    proc = subprocess.Popen(_train_cmd(run, data, TOTAL), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    ckpt = run / "gvf" / "checkpoint.pt"
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists() and load_checkpoint(ckpt)["step"] >= 40:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed: make it longer"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert not (run / "gvf" / "DONE").exists()
    subprocess.run(_train_cmd(run, data, TOTAL), check=True, env=env, capture_output=True, timeout=300)
    a, b = load_checkpoint(full / "gvf" / "checkpoint.pt"), load_checkpoint(run / "gvf" / "checkpoint.pt")
    assert a["step"] == b["step"] == TOTAL
    # the summary's time is this process's: it says from which update it ran
    assert json.loads((full / "gvf" / "DONE").read_text())["resumed_at"] == 0
    assert 40 <= json.loads((run / "gvf" / "DONE").read_text())["resumed_at"] < TOTAL
    # the final buffer's rho statistics travel with the stage and match after a resume
    done_full, done_run = (json.loads((d / "gvf" / "DONE").read_text()) for d in (full, run))
    assert done_full["buffer"] == done_run["buffer"] and 0 < done_full["buffer"]["rho_ess"] <= 1
    for k, v in a["gvf_loss"].items():
        assert torch.equal(v, b["gvf_loss"][k]), k
    names = sorted(p.name for p in (full / "gvf" / "gvf" / "scalars").glob("*.csv"))
    assert names and names == sorted(p.name for p in (run / "gvf" / "gvf" / "scalars").glob("*.csv"))
    for name in names:
        assert (full / "gvf" / "gvf" / "scalars" / name).read_bytes() == \
               (run / "gvf" / "gvf" / "scalars" / name).read_bytes(), name


class _Counter(RunLoop):
    """A minimal learner: counts; its state is the count."""
    exp_name = "count"

    def __init__(self, out_dir, total=10):
        self._init_loop(config={"total": total}, out_dir=out_dir, total=total, log_every=3, checkpoint_every=4)
        self.value = torch.zeros(())

    def update(self):
        self.value += 1
        return {"value": self.value.clone()}

    def learner_state(self):
        return {"value": self.value}

    def load_learner_state(self, state):
        self.value = state["value"].clone()


def test_run_loop_logs_every_log_every_and_checkpoints(tmp_path):
    c = _Counter(tmp_path)
    trace = c.train()
    assert [r["value"] for r in trace] == list(map(float, range(1, 11)))
    rows = (tmp_path / "count" / "scalars" / "value.csv").read_text()
    assert rows == "3,3.0\n6,6.0\n9,9.0\n"
    assert load_checkpoint(tmp_path / "checkpoint.pt")["step"] == 10
    d = _Counter(tmp_path, total=12)
    with pytest.raises(ValueError, match="total: checkpoint 10 != now 12"):
        d.resume()


def test_a_deferred_nonfinite_flag_stops_before_checkpoint_pt(tmp_path):
    """On an accelerator the NaN flag is read at logging steps; a checkpoint between two of them
    reads it first, so checkpoint.pt never holds non-finite weights (simulated on the CPU)."""
    c = _Counter(tmp_path)
    c.train(2)
    good = (tmp_path / "checkpoint.pt").read_bytes()  # written at the end of train(2)
    c.value += 100.0  # "non-finite" weights of a later step
    c._nonfinite, c._nonfinite_names = torch.tensor(True), ["loss_x"]
    with pytest.raises(NonFiniteLossError, match="'loss_x' became non-finite by step 2"):
        c.save_checkpoint()
    assert (tmp_path / "checkpoint.pt").read_bytes() == good
    assert float(load_checkpoint(tmp_path / "nonfinite_step2.pt")["value"]) == 102.0


def test_generator_state_of_another_device_type_reseeds_deterministically():
    from gvfrl.training import generator_state, restore_generator
    g = torch.Generator().manual_seed(3)
    same = generator_state(g)
    draw = torch.rand(3, generator=g)
    restore_generator(g, same)
    assert torch.equal(torch.rand(3, generator=g), draw)  # same device type: exact
    foreign = {"device": "cuda", "state": torch.arange(16, dtype=torch.uint8)}
    with pytest.warns(RuntimeWarning, match="re-seeded"):
        restore_generator(g, foreign)
    a = torch.rand(3, generator=g)
    with pytest.warns(RuntimeWarning):
        restore_generator(g, foreign)
    assert torch.equal(torch.rand(3, generator=g), a)
