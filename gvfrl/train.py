"""``python -m gvfrl.train algo=<name> env=<jackal|torcs> ...``: train one agent.

Offline (Jackal, from a processed bag dataset ``dataset=<folder>``):
  * ``algo=gvf``: the GVF predictions and the behavior discriminator (Algorithm 2);
  * ``algo=gvf_bcq``: the same, then BCQ on the predictive representation psi;
  * ``algo=e2e_bcq``: the end-to-end baseline, BCQ on pixels with a shared extractor;
  * ``algo=lowdim_bcq``: the oracle ceiling, BCQ on the true [alpha, beta, last action, speed].
Online (TORCS-like, Algorithm 1): ``algo=gvf_ddpg | gvf_ddpg_myopic | gvf_ddpg_single |
ddpg_image | ddpg_lowdim`` with ``env=torcs`` (see docs/ddpg.md).

Every stage checkpoints into the run folder and ``resume=true`` (default) continues a killed
run where it stopped; a finished stage is not redone. The deployable policy is written to
``<run>/policy.pt`` (load it with :func:`gvfrl.agents.offline.load_policy`).
"""

from __future__ import annotations

import importlib.util
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import hydra
from omegaconf import MISSING, DictConfig

from .config import register_configs as _register_env_configs

__all__ = ["TrainConfig", "run", "main"]

OFFLINE = ("gvf", "gvf_bcq", "e2e_bcq", "lowdim_bcq")


@dataclass
class ReplayOptions:
    """``replay.*``: where the offline replay keeps the dataset (gvfrl.data.make_offline_replay)."""

    storage: str = "auto"  # auto: device when it is CUDA and the images fit in max_fraction of its free memory
    max_fraction: float = 0.8


@dataclass
class TrainConfig:
    """Top level of ``conf/train.yaml``."""

    env: Any = MISSING
    algo: Any = MISSING
    dataset: str = "outputs/data/demo"  # processed dataset folder (offline algos)
    seed: int = 0
    out_dir: Optional[str] = None  # None: Hydra's run folder
    resume: bool = True
    progress: bool = True
    # where the networks, optimizers and updates run: auto (CUDA when present) | cpu | cuda | cuda:N
    device: str = "auto"
    # torch.compile of the update step; CUDA graphs around it (CUDA only) - sota's flags
    compile: bool = False
    cudagraphs: bool = False
    # the offline replay's storage: auto | device (dataset resident on `device`) | host (memmap)
    replay: ReplayOptions = field(default_factory=lambda: ReplayOptions())
    # glibc keeps freed memory for reuse (gvfrl.malloc): +14% (paper-sized GVF) to +24%
    # (GVF-DDPG) updates/s, but -5 to -10% with the light networks; on at the paper's scale
    keep_freed_memory: bool = False


def register_configs():
    cs = _register_env_configs()
    from .agents.offline_config import register_configs as reg_offline
    reg_offline(cs)
    if importlib.util.find_spec("gvfrl.agents.ddpg_config") is not None:
        from .agents.ddpg_config import register_configs as reg_ddpg
        reg_ddpg(cs)
    cs.store(name="train_schema", node=TrainConfig)
    return cs


def _out_dir(cfg) -> Path:
    if cfg.get("out_dir"):
        return Path(cfg.out_dir)
    from hydra.core.hydra_config import HydraConfig
    return Path(HydraConfig.get().runtime.output_dir)


def _done(path: Path) -> bool:
    return (path / "DONE").exists()


def _mark_done(path: Path, info: dict) -> None:
    (path / "DONE").write_text(json.dumps(info, indent=2))


def _resume_or_refuse(trainer, cfg, folder: Path, what: str) -> None:
    """Resume (``resume=true``) or refuse to overwrite an existing run."""
    if cfg.resume:
        trainer.resume()
    elif (folder / "checkpoint.pt").exists():
        raise FileExistsError(f"{folder}: a {what} run is there; use resume=true to continue it or "
                              "another out_dir")


def _train(trainer, cfg) -> dict:
    """Train to the end; ``seconds`` of this process and the update it ``resumed_at`` (0 for a
    fresh run), so that a resumed run's time is not read as the whole run's."""
    first, t0 = trainer.step, time.time()
    trainer.train(progress=cfg.progress, trace=False)
    return {"seconds": time.time() - t0, "resumed_at": first}


def run_offline(cfg, out: Path) -> dict:
    """GVF (``algo=gvf``), then BCQ on psi (``gvf_bcq``), or BCQ on pixels (``e2e_bcq``) or on
    the true low-dimensional state (``lowdim_bcq``)."""
    from .agents.builders import make_bcq_trainer, make_gvf_trainer, save_predictor
    from .agents.offline import save_policy
    from .data.dataset import open_dataset
    ds, _ = open_dataset(cfg.dataset)
    name = cfg.algo.name
    summary: dict = {"algo": name, "dataset": str(cfg.dataset), "rows": int(ds.shape[0])}
    gvf = None
    if name in ("gvf", "gvf_bcq"):
        gdir = out / "gvf"
        gvf = make_gvf_trainer(cfg, ds, gdir)
        planned = gvf.planned_passes()
        if planned is not None and planned < 1 and not gvf.config.data_passes:
            print(f"gvfrl.train: note: this GVF run reads only {planned:.0%} of the dataset's transitions "
                  f"(warmup {gvf.config.warmup} + {gvf.total} updates x {gvf.push_rate:g} per update); "
                  "algo.gvf.data_passes=1.7 reads them all, at the paper's ratio (docs/gvf.md, feeding)")
        _resume_or_refuse(gvf, cfg, gdir, "GVF")
        if not (_done(gdir) and gvf.step >= gvf.total):  # a finished stage is not redone
            timing = _train(gvf, cfg)
            hist = gvf.history[-min(len(gvf.history), 100):]
            _mark_done(gdir, {"updates": gvf.step, **timing, **gvf.data_read(),
                              "final": {k: sum(float(h[k]) for h in hist) / max(len(hist), 1)
                                        for k in (hist[0] if hist else {})},
                              "buffer": gvf.rho_stats()})
        summary["gvf"] = json.loads((gdir / "DONE").read_text())
        save_predictor(out / "predictor.pt", gvf)
        if name == "gvf":
            return summary
    bcq, spec = make_bcq_trainer(cfg, ds, out / "bcq", gvf if name == "gvf_bcq" else None)
    _resume_or_refuse(bcq, cfg, out / "bcq", "BCQ")
    timing = _train(bcq, cfg)
    save_policy(out / "policy.pt", name, bcq, gvf.predictor if gvf is not None else None, spec)
    summary["bcq"] = {"updates": bcq.step, **timing}
    return summary


def run_online(cfg, out: Path) -> dict:
    """GVF-DDPG and the DDPG baselines (TORCS-like): :func:`gvfrl.agents.ddpg_trainer.train`."""
    from .agents.ddpg_trainer import train as train_online
    return train_online(cfg)


def run(cfg) -> dict:
    """Train the configured algorithm; returns a summary (also written to the run folder)."""
    if cfg.get("keep_freed_memory", False):
        from .malloc import keep_freed_memory
        keep_freed_memory()  # reuse freed tensor memory instead of page-faulting it in each step
    out = _out_dir(cfg)
    out.mkdir(parents=True, exist_ok=True)
    name = cfg.algo.name
    t0 = time.time()
    summary = run_offline(cfg, out) if name in OFFLINE else run_online(cfg, out)
    summary = dict(summary or {})
    summary["wall_seconds"] = time.time() - t0
    (out / "train_summary.json").write_text(json.dumps(summary, indent=2, default=str))
    return summary


register_configs()


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
def main(cfg: DictConfig) -> None:
    summary = run(cfg)
    print(json.dumps(summary, indent=2, default=str))


if __name__ == "__main__":
    main()
