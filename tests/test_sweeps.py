"""Sweeps from the plain command line: env-dependent default algo, and submitit's launcher."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def test_env_picks_its_default_algo():
    """env=torcs alone composes GVF-DDPG (an online schema), env=jackal GVF-BCQ: a multirun's
    first compose (without the swept algo=...) then accepts the online algo keys."""
    from hydra import compose, initialize_config_dir
    import gvfrl.train  # noqa: F401  (registers the schemas)
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        assert compose("train").algo.name == "gvf_bcq"
        torcs = compose("train", overrides=["env=torcs", "algo.total_frames=300"])
        assert torcs.algo.name == "gvf_ddpg" and torcs.algo.total_frames == 300
        chosen = compose("train", overrides=["env=torcs", "algo=ddpg_lowdim", "algo.total_frames=300"])
        assert chosen.algo.agent == "ddpg_lowdim" and chosen.algo.total_frames == 300
        with pytest.raises(Exception, match="total_frames"):  # an offline algo has no frames
            compose("train", overrides=["algo.total_frames=300"])


@pytest.mark.slow
def test_plain_multirun_over_online_algos(tmp_path):
    """`python -m gvfrl.train -m env=torcs algo=gvf_ddpg,ddpg_lowdim algo.total_frames=...`
    (it failed with "Key 'total_frames' not in 'BCQAlgoConfig'")."""
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "gvfrl.train", "-m", "env=torcs", "algo=gvf_ddpg,ddpg_lowdim",
           "algo.total_frames=30", "algo.warmup=16", "algo.capacity=64", "algo.batch_size=8", "algo.light=true",
           "algo.hidden=[16,16]", "algo.eval_every=0", "algo.eval_max_steps=4", "algo.eval_roads=[dirt-4]",
           "env.roads=[dirt-2]", "progress=false", "device=cpu", f"hydra.sweep.dir={out}"]
    r = subprocess.run(cmd, env=_env(), cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    agents = sorted(json.loads((out / str(i) / "summary.json").read_text())["agent"] for i in (0, 1))
    assert agents == ["ddpg_lowdim", "gvf_ddpg"]
    for i in (0, 1):
        assert json.loads((out / str(i) / "summary.json").read_text())["frames"] == 30


@pytest.mark.slow
def test_submitit_local_runs_one_job_per_sweep_point(tmp_path):
    """The SLURM launcher's code path (hydra-submitit-launcher) on this machine: two seeds,
    two jobs, two complete runs with their own seeds."""
    from gvfrl.data.synthetic import write_synthetic_dataset_folder
    data = write_synthetic_dataset_folder(tmp_path / "ds", 60, 12, 24, seed=1)
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "gvfrl.train", "-m", "hydra/launcher=submitit_local_test", "algo=gvf",
           f"dataset={data}", "seed=0,1", "algo.gvf.total_updates=4", "algo.gvf.capacity=96", "algo.gvf.warmup=48",
           "algo.gvf.batch_size=16", "algo.gvf.light=true", "algo.gvf.push_chunk=8", "algo.gvf.log_every=2",
           "progress=false", "device=cpu", f"hydra.sweep.dir={out}"]
    r = subprocess.run(cmd, env=_env(), cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    seeds = []
    for i in (0, 1):
        summary = json.loads((out / str(i) / "train_summary.json").read_text())
        assert summary["gvf"]["updates"] == 4
        cfg = (out / str(i) / ".hydra" / "config.yaml").read_text()
        seeds.append([line for line in cfg.splitlines() if line.startswith("seed:")][0])
        assert (out / str(i) / "predictor.pt").exists()
    assert seeds == ["seed: 0", "seed: 1"]
