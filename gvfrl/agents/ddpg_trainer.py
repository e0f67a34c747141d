"""The online run of GVF-DDPG and the DDPG baselines on the shared run loop.

:class:`OnlineDDPGTrainer` is a :class:`gvfrl.training.RunLoop` whose step counter counts
environment frames: one step of the loop is one collector iteration (``frames_per_batch``
frames) followed, after ``warmup``, by ``frames * updates_per_frame`` updates of the agent
(a whole number: the config check requires it)
(:class:`gvfrl.agents.ddpg.OnlineDDPGAgent`). The loop owns logging (``train_*`` every
``log_every`` frames), checkpoints, the NaN stop and exact resume; this module adds the
collector, the replay, the periodic evaluation on the test tracks (``eval_*``) and the final
summary. :func:`train` is the entry point of ``python -m gvfrl.train algo=gvf_ddpg env=torcs``.
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase

from torchrl.collectors import Collector

from ..data.replay import TransitionReplay
from ..training import RunLoop, seed_everything
from .ddpg import NEXT_KEYS, ROOT_KEYS, OnlineDDPGAgent
from .ddpg_config import check_algo_config
from ..evaluation.torcs import EVAL_METRICS, evaluate
from .online import make_online_env, unwrapped_envs

__all__ = ["OnlineDDPGTrainer", "train", "write_predictor", "export_predictor"]


def _select_transition(td: TensorDictBase) -> TensorDictBase:
    root = [k for k in ROOT_KEYS if k in td.keys()]
    nxt = [("next", k) for k in NEXT_KEYS if k in td.get("next").keys()]
    return td.select(*root, *nxt)


class _StorePsi:
    """psi(s), psi(s') from the predictor at write time (``psi_mode="stored"``)."""

    def __init__(self, agent: OnlineDDPGAgent) -> None:
        self.agent = agent

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        psi, psi_next = self.agent.compute_psi(td)
        td.set("psi", psi)
        td.get("next").set("psi", psi_next)
        return td


class OnlineDDPGTrainer(RunLoop):
    """The online run: collector, replay, updates, evaluation (module docstring).

    Args:
        algo: the ``algo`` config (:class:`DDPGAlgoConfig` fields).
        env_cfg: the ``env`` config (:class:`gvfrl.config.TorcsEnvConfig`).
        seed: run seed (networks, env, exploration, replay sampling).
        out_dir: where CSVs, traces and checkpoints go.
        device: ``auto | cpu | cuda | cuda:N``: the policy forward, the replay and the
            updates; the environments always step on the CPU (``BatchedGymEnv``) and the
            collector moves observations to the policy's device and stores there.
        compile, cudagraphs: of the agent's update step (:meth:`OnlineDDPGAgent.learn`; the
            batches are drawn outside it).
    """

    exp_name = "ddpg"
    step_name = "frame"
    RESUMABLE_CHANGES = ("total_frames", "log_every", "checkpoint_every", "eval_every", "eval_max_steps",
                         "eval_roads", "torch_threads")

    def __init__(self, algo, env_cfg, seed: int, out_dir: str | os.PathLike, device="cpu", *,
                 compile: bool = False, cudagraphs: bool = False) -> None:
        check_algo_config(algo)
        self._init_loop(config=algo, out_dir=out_dir, total=algo.total_frames, log_every=algo.log_every,
                        checkpoint_every=algo.checkpoint_every, device=device)
        self.cfg, self.env_cfg, self.seed = algo, env_cfg, int(seed)
        if algo.torch_threads:
            torch.set_num_threads(int(algo.torch_threads))
        seed_everything(self.seed)
        self.low_dim = algo.agent == "ddpg_lowdim"
        self.agent = OnlineDDPGAgent(algo, env_cfg.max_speed_kmh, device=self.device, capturable=cudagraphs)
        self.agent.compile_learn(compile=compile, cudagraphs=cudagraphs)
        self.env = make_online_env(env_cfg, cumulants=list(algo.cumulants), low_dim=self.low_dim, seed=self.seed,
                                   num_envs=algo.num_envs)
        self.replay = TransitionReplay(algo.capacity, importance=self.agent.importance(),
                                       generator=torch.Generator().manual_seed(self.seed), device=self.device)
        self.store_psi = _StorePsi(self.agent) if (self.agent.is_gvf and algo.psi_mode == "stored") else None
        self.updates = 0
        self.eval_roads = list(algo.eval_roads) if algo.eval_roads else list(env_cfg.test_roads)
        self._eval_envs: dict = {}
        self.policy = self.agent.exploration_policy(self.env.action_spec)
        self.collector = self._make_collector(algo.total_frames)
        self._batches = None
        self._record: dict = {}
        self._frames_of_step = 0
        self.wall_s = 0.0
        self._t0 = None
        info = {"name": algo.name, "agent": algo.agent, "seed": self.seed, "gammas": list(algo.gammas)}
        (self.out_dir / "run_info.json").write_text(json.dumps(info))

    @property
    def frames(self) -> int:
        """Environment frames collected (the loop's step counter)."""
        return self.step

    def _make_collector(self, total_frames: int) -> Collector:
        self._batches = None
        on_device = {} if self.device.type == "cpu" else {
            "env_device": "cpu", "policy_device": self.device, "storing_device": self.device}
        return Collector(self.env, self.policy, frames_per_batch=self.cfg.frames_per_batch,
                         total_frames=max(int(total_frames), self.cfg.frames_per_batch), trust_policy=True,
                         **on_device)

    # ------------------------------------------------------------ the step
    def _push(self, data: TensorDictBase) -> None:
        data = _select_transition(data.reshape(-1))
        if self.store_psi is not None:
            data = self.store_psi(data)
        if not self.agent.is_gvf:
            data.set("rho", torch.ones(data.shape, device=data.device))
        self.replay.extend(data)

    def update(self) -> dict:
        """One collector iteration, then its updates once the buffer holds ``warmup`` items.

        Returns the last update's diagnostics (those of an earlier step during a pause in
        updating never happen: after warm-up every step updates); empty before warm-up.
        """
        if self._batches is None:
            self._batches = iter(self.collector)
        data = next(self._batches)
        self._push(data)
        n = data.numel()
        self._frames_of_step = n
        if len(self.replay) >= self.cfg.warmup:
            for _ in range(int(round(n * float(self.cfg.updates_per_frame)))):
                self._record = self.agent.update(self.replay, check=self.check_finite)
                self.updates += 1
        return self._record

    def steps_of(self, metrics: dict) -> int:
        return self._frames_of_step

    def log_metrics(self, metrics: dict) -> dict[str, float]:
        rows: dict[str, float] = {}
        for key, value in metrics.items():
            if key == "td_errors":
                for n, v in zip(self.agent.gvf.gvf_names, value.tolist()):
                    rows[f"train_td_error_{n}"] = v
                rows["train_td_error_mean"] = float(value.mean())
            else:
                rows[f"train_{key}"] = float(value.float().mean()) if torch.is_tensor(value) else float(value)
        rows["train_buffer_size"] = len(self.replay)
        if self.replay.importance is not None and len(self.replay):
            rows["train_rho_ess"] = self.replay.rho_ess
        return rows

    def after_step(self, metrics: dict, before: int) -> None:
        cfg = self.cfg
        if cfg.eval_every and self.step // cfg.eval_every > before // cfg.eval_every and self.step < cfg.total_frames:
            self.run_evaluation()

    # ---------------------------------------------------------- evaluation
    def run_evaluation(self, keep_traces: bool = False) -> dict:
        """Evaluates on the test tracks and logs ``eval_<metric>_<road>`` and ``..._mean``."""
        self.agent.eval()
        try:
            res = evaluate(self.agent.deterministic_policy(), self.env_cfg, self.eval_roads,
                           max_steps=self.cfg.eval_max_steps, seed=self.seed, low_dim=self.low_dim,
                           envs=self._eval_envs, keep_traces=keep_traces)
        finally:
            self.agent.train()
        for metric in EVAL_METRICS:
            vals = [res[r][metric] for r in self.eval_roads]
            for road, v in zip(self.eval_roads, vals):
                self.logger.log_scalar(f"eval_{metric}_{road}", float(v), self.step)
            self.logger.log_scalar(f"eval_{metric}_mean", float(np.mean(vals)), self.step)
        return res

    # ------------------------------------------------------------ training
    def train(self, max_frames: int | None = None, *, progress: bool = False) -> dict:
        """Runs until ``total_frames`` (or ``max_frames`` more frames); returns a summary."""
        return super().train(max_frames, progress=progress, trace=False)

    def on_train_start(self) -> None:
        self._t0 = time.time()
        if self.step == 0 and self.cfg.eval_every:
            self.run_evaluation()

    def _wall(self) -> float:
        return self.wall_s + (time.time() - self._t0 if self._t0 is not None else 0.0)

    def on_train_end(self, records) -> dict:
        self.wall_s, self._t0 = self._wall(), None
        if self.step >= self.cfg.total_frames:
            return self.finish()
        self.save_checkpoint()
        return {"frames": self.frames, "updates": self.updates, "finished": False}

    def finish(self) -> dict:
        """Final evaluation with lane traces (Fig. 28), a final checkpoint, GVF-DDPG's
        ``predictor.pt`` and, last, summary.json (its presence marks the run finished)."""
        res = self.run_evaluation(keep_traces=True)
        with open(self.out_dir / "lane_traces.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["road", "step", "alpha", "speed_cmd"])
            for road in self.eval_roads:
                tr = res[road]["trace"]
                for i, (a, c) in enumerate(zip(tr["alpha"], tr["speed_cmd"])):
                    w.writerow([road, i, f"{a:.5f}", f"{c:.5f}"])
        summary = {
            "name": self.cfg.name, "agent": self.cfg.agent, "seed": self.seed, "frames": self.frames,
            "updates": self.updates, "wall_s": round(self.wall_s, 1), "finished": True,
            "final_eval": {r: {k: v for k, v in m.items() if k != "trace"} for r, m in res.items()},
        }
        self.save_checkpoint()  # and GVF-DDPG's predictor.pt
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=1))  # last: marks the run done
        return summary

    def save_predictor(self, path) -> Path:
        """The GVF predictor as a ``predictor.pt`` (:func:`write_predictor`)."""
        return write_predictor(self.agent, self.cfg, self.frames, path)

    def save_checkpoint(self, name: str = "checkpoint.pt") -> Path:
        """The run loop's checkpoint; GVF-DDPG also refreshes ``predictor.pt`` beside it (its
        ``frames`` say when), so the predictions can be checked while the run goes on."""
        path = super().save_checkpoint(name)
        if self.agent.is_gvf and name == "checkpoint.pt":
            self.save_predictor(self.out_dir / "predictor.pt")
        return path

    # -------------------------------------------------------- checkpoints
    def learner_state(self) -> dict:
        """Models, optimizers, replay content, envs, collector carrier, counters."""
        return {
            "frames": self.step, "updates": self.updates, "wall_s": self._wall(),
            "agent": self.agent.state_dict(), "optim": self.agent.optim_state(),
            "ddpg_loss": self.agent.ddpg_loss.state_dict(),
            "env": pickle.dumps(unwrapped_envs(self.env)),
            "carrier": self.collector._carrier.clone(),
            "collector": {"frames": self.collector._frames, "iter": self.collector._iter},
            "replay": self.replay.state_dict() if self.cfg.checkpoint_replay else None,
        }

    def load_state_dict(self, state: dict) -> None:
        if "step" not in state:  # written before the run loop: the counter was "frames"
            state = {**state, "step": state["frames"]}
        super().load_state_dict(state)

    def load_learner_state(self, state: dict) -> None:
        """Restores :meth:`learner_state` into a freshly built trainer of the same config."""
        self.updates = int(state["updates"])
        self.wall_s = float(state.get("wall_s", 0.0))
        self.agent.load_state_dict(state["agent"])
        self.agent.ddpg_loss.load_state_dict(state["ddpg_loss"])
        self.agent.load_optim_state(state["optim"])
        if state["replay"] is not None:
            self.replay.load_state_dict(state["replay"])
        carrier = state["carrier"]
        if carrier.batch_dims == 0:  # written by a GymWrapper (unbatched) env, before num_envs
            carrier = carrier.unsqueeze(0)
        if carrier.batch_size != self.env.batch_size:
            raise ValueError(f"checkpoint's collector carrier has batch size {tuple(carrier.batch_size)}, "
                             f"the env {tuple(self.env.batch_size)} (algo.num_envs = {self.cfg.num_envs})")
        self._restore_envs(state["env"])
        self.collector.shutdown()
        self.collector = self._make_collector(self.cfg.total_frames - self.step)
        self._restore_envs(state["env"])  # building the collector reset the envs
        self.collector._carrier.update(carrier)

    def _restore_envs(self, blob: bytes) -> None:
        saved = pickle.loads(blob)
        saved = saved if isinstance(saved, list) else [saved]  # checkpoints of one unbatched env
        envs = unwrapped_envs(self.env)
        if len(saved) != len(envs):
            raise ValueError(f"checkpoint holds {len(saved)} env(s) but algo.num_envs = {len(envs)}")
        for env, state in zip(envs, saved):
            env.__dict__.update(state.__dict__)

    def close(self) -> None:
        """Shuts the collector down."""
        self.collector.shutdown()


def write_predictor(agent: OnlineDDPGAgent, algo, frames: int, path) -> Path:
    """GVF-DDPG's predictor as a ``predictor.pt`` that :func:`gvfrl.evaluation.predictions.load_predictor`
    reads (state_dict, n_phi, gammas, light, image_hw, speed_scale = 1 / max_speed_kmh, and the
    frames it had seen): ``python -m gvfrl.readability --config-name readability_torcs
    gvf_predictor=<it>``. Written atomically."""
    from .ddpg import IMAGE_HW
    if not agent.is_gvf:
        raise ValueError(f"write_predictor: agent {agent.agent!r} has no GVF predictor (only gvf_ddpg)")
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    torch.save({"state_dict": agent.predictor.state_dict(), "n_phi": agent.n_phi,
                "gammas": [float(g) for g in algo.gammas], "light": bool(algo.light),
                "image_hw": list(IMAGE_HW), "speed_scale": agent.speed_scale,
                "cumulants": list(algo.cumulants), "frames": int(frames)}, tmp)
    os.replace(tmp, path)
    return path


def export_predictor(checkpoint, out=None, max_speed_kmh: float = 100.0) -> Path:
    """``predictor.pt`` from a GVF-DDPG run's ``checkpoint.pt`` (default: beside it), e.g. of a
    run written before predictor.pt was refreshed at each checkpoint. ``max_speed_kmh``: the
    run's ``env.max_speed_kmh`` (the speed normalisation)."""
    from ..training.checkpoint import load_checkpoint
    from .ddpg_config import DDPGAlgoConfig
    checkpoint = Path(checkpoint)
    state = load_checkpoint(checkpoint)
    fields = set(DDPGAlgoConfig.__dataclass_fields__)
    algo = OmegaConf.structured(DDPGAlgoConfig(**{k: v for k, v in state["config"].items() if k in fields}))
    if algo.agent != "gvf_ddpg":
        raise ValueError(f"export_predictor: {checkpoint} is a {algo.agent!r} run, which has no GVF predictor")
    agent = OnlineDDPGAgent(algo, max_speed_kmh)
    agent.load_state_dict(state["agent"])
    return write_predictor(agent, algo, int(state["step"]), out or checkpoint.parent / "predictor.pt")


def _out_dir(cfg) -> Path:
    out = OmegaConf.select(cfg, "out_dir", default=None)
    if out:
        return Path(str(out))
    try:
        from hydra.core.hydra_config import HydraConfig
        return Path(HydraConfig.get().runtime.output_dir)
    except Exception as err:  # noqa: BLE001 - not under Hydra and no out_dir
        raise ValueError("train(cfg): set cfg.out_dir (no Hydra run directory is available)") from err


def train(cfg) -> dict:
    """Trains the agent of ``cfg.algo`` on ``cfg.env`` (composed Hydra config); returns the summary.

    Reads ``cfg.algo`` (:class:`DDPGAlgoConfig`), ``cfg.env`` (TorcsEnvConfig), ``cfg.seed``,
    ``cfg.device`` and ``cfg.out_dir`` (or Hydra's run directory). Resumes from
    ``<out_dir>/checkpoint.pt`` when it exists (unless ``cfg.resume`` is false); a finished run
    returns its stored summary.
    """
    out = _out_dir(cfg)
    done = out / "summary.json"
    if done.exists():
        return json.loads(done.read_text())
    seed = int(OmegaConf.select(cfg, "seed", default=0))
    device = OmegaConf.select(cfg, "device", default="cpu")
    trainer = OnlineDDPGTrainer(cfg.algo, cfg.env, seed, out, device=device,
                                compile=bool(OmegaConf.select(cfg, "compile", default=False)),
                                cudagraphs=bool(OmegaConf.select(cfg, "cudagraphs", default=False)))
    try:
        if bool(OmegaConf.select(cfg, "resume", default=True)):
            trainer.resume()
        return trainer.train(progress=bool(OmegaConf.select(cfg, "progress", default=False)))
    finally:
        trainer.close()
