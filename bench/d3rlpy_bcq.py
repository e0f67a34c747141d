"""d3rlpy 2.8.1's BCQ, configured as bench_bcq's: updates per second (one JSON line per figure).

d3rlpy pins ``gymnasium==1.0.0``, so it cannot live in the project's environment;
``make bench-d3rlpy`` builds ``.venv-d3rlpy`` (d3rlpy and its pure-Python dependencies, without
their pins, over the project's torch) and ``bench_bcq.py`` runs this script there, right after
its own figures, and prints the ratios.

Configuration (as bench_bcq): batch 128, 10 action samples (target and action selection),
2 critics, every network 2 hidden layers of 256 (d3rlpy's ``VectorEncoderFactory([256, 256])``
plus its output layer, as our heads), latent 4 (d3rlpy: 2 x action size = 4), Adam.
Observations: psi (11 floats); images 1x60x120 uint8 scaled by /255, with the conv stack of
gvfrl's Fig. 10 extractor (32-64-64-128, kernels 5-3-3-3, stride 2; d3rlpy pads no conv and
ends in a 512-unit layer), one CNN per network as d3rlpy builds them. Only ``algo.update``
on a pre-sampled minibatch is timed (d3rlpy's per-transition replay sampling is left out).

Usage: .venv-d3rlpy/bin/python bench/d3rlpy_bcq.py [--quick] [--threads T]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
import torch

BATCH, SAMPLES = 128, 10


def make_dataset(image: bool, n: int = 2000):
    import d3rlpy
    rng = np.random.default_rng(0)
    if image:
        obs = rng.integers(0, 256, (n, 1, 60, 120), dtype=np.uint8)
    else:
        obs = rng.normal(size=(n, 11)).astype(np.float32)
    actions = np.stack([rng.uniform(-np.pi / 2, np.pi / 2, n), rng.uniform(0.1, 0.6, n)], 1)
    rewards = rng.normal(size=(n, 1)).astype(np.float32)
    terminals = np.zeros(n)
    terminals[n // 2 - 1] = terminals[-1] = 1
    return d3rlpy.dataset.MDPDataset(obs, actions.astype(np.float32), rewards, terminals)


def make_bcq(image: bool, dataset):
    import d3rlpy
    vec = d3rlpy.models.VectorEncoderFactory(hidden_units=[256, 256])
    enc = (d3rlpy.models.PixelEncoderFactory(
        filters=[[32, 5, 2], [64, 3, 2], [64, 3, 2], [128, 3, 2]], feature_size=512)
        if image else vec)
    cfg = d3rlpy.algos.BCQConfig(
        batch_size=BATCH, n_action_samples=SAMPLES, n_critics=2,
        actor_encoder_factory=enc, critic_encoder_factory=enc, imitator_encoder_factory=enc,
        action_scaler=d3rlpy.preprocessing.MinMaxActionScaler(
            minimum=np.array([-np.pi / 2, 0.1]), maximum=np.array([np.pi / 2, 0.6])),
        observation_scaler=d3rlpy.preprocessing.PixelObservationScaler() if image else None,
        actor_learning_rate=1e-4, critic_learning_rate=1e-4, imitator_learning_rate=1e-4)
    algo = cfg.create(device="cpu:0")
    algo.build_with_dataset(dataset)
    return algo


def measure(image: bool, seconds: float) -> float:
    ds = make_dataset(image)
    algo = make_bcq(image, ds)
    batches = [ds.sample_transition_batch(BATCH) for _ in range(4)]
    for b in batches[:2]:  # warm-up
        algo.update(b)
    best, t_end, k = float("inf"), time.perf_counter() + seconds, 0
    while k < 3 or time.perf_counter() < t_end:
        t = time.perf_counter()
        algo.update(batches[k % len(batches)])
        best = min(best, time.perf_counter() - t)
        k += 1
    return 1.0 / best  # fastest update, as bench_bcq keeps for both sides


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore")
    import d3rlpy
    for name, image, seconds in (("psi", False, 3.0), ("e2e_image", True, 8.0)):
        v = measure(image, seconds / (3 if args.quick else 1))
        print(json.dumps({"name": f"d3rlpy_bcq_updates_per_s_{name}", "value": round(v, 2),
                          "unit": "updates/s", "d3rlpy": d3rlpy.__version__,
                          "threads": args.threads}), flush=True)


if __name__ == "__main__":
    main()
