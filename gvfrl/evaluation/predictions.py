"""Are the predictions right? Learned GVFs phi against their Monte Carlo truth in the simulator.

For each road x direction of the config, a lap is driven by the bag collector's random-walk
controller (the training data's behavior) in ``JackalLaneEnv`` with its image effects; every
``every_s`` seconds the state is kept: the observation the predictor sees (``pixels``,
``speed``, ``last_action``) and the simulator state (:class:`~.gvf_truth.SimState`). The
predictor's phi of every kept observation is compared with the true GVF of its simulator
state (:func:`~.gvf_truth.monte_carlo_gvf_in_sim`, rollouts of tau) per prediction
(cumulant x gamma): mean absolute error, Pearson correlation and mean error (bias), over
each road and over the groups ``train`` (training roads), ``test`` (intact test roads) and
``test-D`` (damaged test roads).

Outputs (:func:`evaluate_predictions`): ``states.csv`` (one row per state: lap, t, s, pose,
speed, last action, and per prediction true, its Monte Carlo standard error and predicted),
``metrics.csv`` and ``metrics.json`` (per scope and prediction), and with plots
``lap_<road>_<direction>.png`` (the laps of ``plot_laps``; by default the first lap of each
road group) and ``scatter.png`` (:mod:`.prediction_plots`).
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from .gvf_truth import SimState, monte_carlo_gvf_in_sim
from .runner import is_damaged, run_seed

__all__ = ["LapStates", "LoadedPredictor", "load_predictor", "sample_lap", "predict",
           "prediction_metrics", "road_group", "evaluate_predictions", "CUMULANT_NAMES"]

CUMULANT_NAMES = ("alpha", "beta")


@dataclass
class LapStates:
    """States kept along one lap: ``obs`` (S, ...) arrays pixels uint8 (S, 1, H, W), speed
    (S, 1) m/s, last_action (S, 2); ``states`` the simulator states; t (s since the start),
    s (m along the road), alpha, beta (labels at the state)."""

    road: str
    direction: str
    obs: dict
    states: list
    t: np.ndarray
    s: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray

    @property
    def name(self) -> str:
        return f"{self.road}_{self.direction}"


@dataclass
class LoadedPredictor:
    """A predictor module (``pixels, speed, last_action -> phi``), its gammas, n_phi, the file
    it came from and the frames its ``pixels`` stack (``frame_lags``, :mod:`gvfrl.data.frames`)."""

    module: torch.nn.Module
    gammas: list
    n_phi: int
    path: str
    frame_lags: tuple = (0,)
    cumulants: tuple = CUMULANT_NAMES
    beta_ahead_m: float | None = None  # the distance (m) of a beta_ahead cumulant (None: not recorded)

    def names(self) -> list[str]:
        """Prediction names in phi order, e.g. ``alpha@0.9`` (GVFLoss.gvf_names)."""
        return [f"{c}@{g:g}" for c in self.cumulants for g in self.gammas]


def load_predictor(path, device: str = "cpu") -> LoadedPredictor:
    """The GVF predictor of a ``predictor.pt`` (``python -m gvfrl.train algo=gvf``: state_dict,
    n_phi, light, gammas, image_hw; a GVF-DDPG run's also ``speed_scale``, its speed in km/h
    normalised inside) or of a GVF-BCQ ``policy.pt`` (its ``predictor`` and ``spec``). Raises
    naming the file and the missing field."""
    from ..modules.networks import make_gvf_predictor
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"predictor: {path} does not exist")
    st = torch.load(path, weights_only=False, map_location="cpu")
    if not isinstance(st, dict):
        raise ValueError(f"predictor: {path} holds a {type(st).__name__}, not a predictor.pt or "
                         "policy.pt dict")
    if "kind" in st:  # policy.pt of gvfrl.agents.offline.save_policy
        if st["kind"] != "gvf_bcq" or st.get("predictor") is None:
            raise ValueError(f"predictor: {path} is a {st['kind']!r} policy without GVF "
                             "predictor (only gvf_bcq policies have one)")
        spec, weights = st.get("spec", {}), st["predictor"]
    else:
        spec, weights = st, st.get("state_dict")
    missing = [k for k in ("n_phi", "gammas") if k not in spec] + (["state_dict"] if weights is None else [])
    if missing:
        raise ValueError(f"predictor: {path} lacks the field(s) {missing}")
    gammas = [float(g) for g in spec["gammas"]]
    n_phi = int(spec["n_phi"])
    cumulants = tuple(str(c) for c in spec.get("cumulants", CUMULANT_NAMES))
    if n_phi != len(cumulants) * len(gammas):
        raise ValueError(f"predictor: {path} has n_phi={n_phi}, but cumulants {list(cumulants)} "
                         f"x gammas {gammas} make {len(cumulants) * len(gammas)}")
    h, w = spec.get("image_hw", (60, 120))
    from ..data.frames import check_frame_lags
    frame_lags = check_frame_lags(spec.get("frame_lags", (0,)), f"predictor: {path}: frame_lags")
    if spec.get("speed_scale") is not None:  # GVF-DDPG's predictor (speed km/h, normalised inside)
        from ..agents.ddpg_networks import make_gvf_modules
        module = make_gvf_modules(int(h), int(w), n_phi, speed_scale=float(spec["speed_scale"]),
                                  light=bool(spec.get("light", False)))[0]
    else:
        module = make_gvf_predictor(int(h), int(w), n_phi, light=bool(spec.get("light", False)),
                                    in_channels=len(frame_lags))
    module.load_state_dict(weights)
    return LoadedPredictor(module.to(device).eval(), gammas, n_phi, str(path), frame_lags, cumulants,
                           None if spec.get("beta_ahead_m") is None else float(spec["beta_ahead_m"]))


def road_group(env) -> str:
    """``train``, ``test`` or ``test-D`` (damaged markings) for the env's road."""
    spec = env.sim.world.spec
    if spec.split in ("train", "train_extra"):
        return "train"
    return "test-D" if is_damaged(spec.name) else "test"


def sample_lap(env, behavior, *, seed: int, duration_s: float, warmup_s: float,
               every_s: float, frame_lags=(0,)) -> LapStates:
    """Drive ``env`` (a JackalLaneEnv, reset here) with the random-walk controller and keep
    the state every ``every_s`` s after ``warmup_s`` s, until ``duration_s`` s. The kept
    ``pixels`` stack the frames of ``frame_lags`` (env steps back since the reset)."""
    from ..data.frames import FrameStack
    from ..sim.controllers import RandomWalkController
    if every_s <= 0 or duration_s <= warmup_s:
        raise ValueError(f"states: need every_s > 0 and duration_s > warmup_s, got every_s="
                         f"{every_s}, warmup_s={warmup_s}, duration_s={duration_s}")
    obs, info = env.reset(seed=seed)
    frames = FrameStack(frame_lags)
    sim = env.sim
    ctl = RandomWalkController.from_settings(sim.road.points, np.random.default_rng([seed, 1]), behavior)
    ctl.reset(*sim.pose[:2])
    dt = env.dt
    every = max(int(round(every_s / dt)), 1)
    first = int(round(warmup_s / dt))
    n_steps = int(round(duration_s / dt))
    keep: dict[str, list] = {k: [] for k in ("pixels", "speed", "last_action", "state", "t", "s",
                                             "alpha", "beta")}
    for k in range(n_steps + 1):
        stacked = frames.push(obs["pixels"])
        if k >= first and (k - first) % every == 0:
            keep["pixels"].append(stacked)
            for key in ("speed", "last_action"):
                keep[key].append(np.array(obs[key]))
            keep["state"].append(SimState.of(sim, env.last_action))
            keep["t"].append(k * dt)
            for key in ("s", "alpha", "beta"):
                keep[key].append(info[key])
        if k == n_steps:
            break
        obs, _, terminated, truncated, info = env.step(ctl.act(*sim.pose))
        if terminated or truncated:
            break
    return LapStates(road=sim.world.name, direction=sim.direction,
                     obs={k: np.stack(keep[k]) for k in ("pixels", "speed", "last_action")},
                     states=keep["state"], t=np.array(keep["t"]), s=np.array(keep["s"]),
                     alpha=np.array(keep["alpha"]), beta=np.array(keep["beta"]))


@torch.no_grad()
def predict(predictor: LoadedPredictor, obs: dict, batch: int = 256) -> np.ndarray:
    """phi (S, n_phi) of the observations ``obs`` (pixels, speed, last_action arrays)."""
    device = next(predictor.module.parameters()).device
    n = len(obs["pixels"])
    out = []
    for i in range(0, n, batch):
        td = TensorDict({k: torch.as_tensor(obs[k][i:i + batch]).to(device)
                         for k in ("pixels", "speed", "last_action")},
                        batch_size=[min(batch, n - i)], device=device)
        out.append(predictor.module(td).get("phi").float().cpu().numpy())
    return np.concatenate(out, 0)


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    if len(a) < 2 or a.std() < 1e-12 or b.std() < 1e-12:
        return None  # undefined for a constant series
    return float(np.corrcoef(a, b)[0, 1])


def prediction_metrics(pred: np.ndarray, true: np.ndarray, se: np.ndarray,
                       names: list[str]) -> dict:
    """Per prediction: n, mae, corr (Pearson; None when either side is constant), bias
    (mean pred - true), true_mean, true_std and mc_se (mean Monte Carlo standard error)."""
    out = {}
    for j, name in enumerate(names):
        p, t = pred[:, j].astype(np.float64), true[:, j]
        out[name] = {"n": int(len(t)), "mae": float(np.abs(p - t).mean()),
                     "corr": _pearson(p, t), "bias": float((p - t).mean()),
                     "true_mean": float(t.mean()), "true_std": float(t.std()),
                     "mc_se": float(np.nanmean(se[:, j])) if np.isfinite(se[:, j]).any() else None}
    return out


def _write_states(path: Path, laps, names) -> None:
    cols = ["lap", "road", "direction", "group", "t", "s", "x", "y", "yaw", "speed",
            "last_steer", "last_speed", "alpha", "beta"]
    for n in names:
        cols += [f"true_{n}", f"se_{n}", f"pred_{n}"]
    with open(path, "w", newline="") as fd:
        w = csv.writer(fd)
        w.writerow(cols)
        for lap, group, truth, pred in laps:
            for i, st in enumerate(lap.states):
                row = [lap.name, lap.road, lap.direction, group, f"{lap.t[i]:.1f}",
                       f"{lap.s[i]:.4f}", f"{st.x:.4f}", f"{st.y:.4f}", f"{st.yaw:.5f}",
                       f"{st.v:.4f}", f"{st.last_action[0]:.5f}", f"{st.last_action[1]:.5f}",
                       f"{lap.alpha[i]:.5f}", f"{lap.beta[i]:.5f}"]
                for j in range(len(names)):
                    row += [f"{truth.mean[i, j]:.6f}", f"{truth.se[i, j]:.6f}", f"{pred[i, j]:.6f}"]
                w.writerow(row)


def _write_metrics(path: Path, scopes: dict) -> None:
    cols = ["scope", "prediction", "n", "mae", "corr", "bias", "true_mean", "true_std", "mc_se"]
    with open(path, "w", newline="") as fd:
        w = csv.writer(fd)
        w.writerow(cols)
        for scope, per in scopes.items():
            for name, m in per.items():
                w.writerow([scope, name] + ["" if m[c] is None else m[c] for c in cols[2:]])


def _evaluate_lap(cfg, predictor: LoadedPredictor, tau, road: str, direction: str):
    """One lap: (LapStates, road group, GVFTruth, predicted phi (S, n_phi))."""
    from ..config import make_env_from_config
    env = make_env_from_config(cfg.env, road=road, direction=direction,
                               time_limit=cfg.states.duration_s + 10.0, random_start=False)
    seed = run_seed(cfg.seed, f"{road}_{direction}")
    lap = sample_lap(env, cfg.states.behavior, seed=seed, duration_s=cfg.states.duration_s,
                     warmup_s=cfg.states.warmup_s, every_s=cfg.states.every_s,
                     frame_lags=predictor.frame_lags)
    if not lap.states:
        raise ValueError(f"lap {road}_{direction}: no state kept (the vehicle left the lane "
                         "during the warmup)")
    truth = monte_carlo_gvf_in_sim(
        env.sim, lap.states, action_low=env.action_low, action_high=env.action_high,
        gammas=predictor.gammas, tau=tau, n_rollouts=cfg.n_rollouts,
        rng=np.random.default_rng([seed, 2]), horizon=cfg.horizon, tol=cfg.truncation_tol,
        scale_cumulant=cfg.scale_cumulant, terminate_off_lane=cfg.terminate_off_lane,
        max_batch=cfg.max_batch, cumulants=predictor.cumulants, beta_ahead_m=predictor.beta_ahead_m)
    group = road_group(env)
    env.close()
    return lap, group, truth, predict(predictor, lap.obs)


def _laps_to_plot(laps, names):
    """The laps named in ``names``; None: the first lap of each road group."""
    if names is not None:
        return [x for x in laps if x[0].name in names]
    first: dict = {}
    for x in laps:
        first.setdefault(x[1], x)
    return list(first.values())


def evaluate_predictions(cfg, out_dir) -> dict:
    """Run the whole check of ``cfg`` (an :class:`EvaluatePredictionsConfig`); write the
    outputs to ``out_dir`` and return the metrics dict (also ``metrics.json``)."""
    from tqdm.auto import tqdm

    from ..gvf.policies import LastActionGaussian
    from ..sim.worlds import list_roads
    from .prediction_plots import lap_figure, scatter_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").unlink(missing_ok=True)  # a rerun is complete only when rewritten
    known = list_roads("jackal")
    bad = [r for r in cfg.states.roads if r not in known]
    if bad:
        raise ValueError(f"states.roads: unknown Jackal road(s) {bad} (known: {known})")
    bad = [d for d in cfg.states.directions if d not in ("ccw", "cw")]
    if bad:
        raise ValueError(f"states.directions: {bad} not 'ccw' or 'cw'")
    if cfg.n_rollouts < 2:
        raise ValueError(f"n_rollouts: need >= 2 (for the Monte Carlo standard error), got {cfg.n_rollouts}")
    grid = [(r, d) for r in cfg.states.roads for d in cfg.states.directions]
    lap_names = [f"{r}_{d}" for r, d in grid]
    if cfg.plot_laps is not None:
        bad = [n for n in cfg.plot_laps if n not in lap_names]
        if bad:
            raise ValueError(f"plot_laps: {bad} not among the laps {lap_names}")
    tau = LastActionGaussian(list(cfg.tau_std), dims=list(cfg.tau_dims))
    from ..training.device import resolve_device
    predictor = load_predictor(cfg.predictor, resolve_device(cfg.device, "device"))
    from .gvf_truth import cumulant_bounds
    try:  # the truth of every cumulant it predicts, at its own beta_ahead distance
        cumulant_bounds(predictor.cumulants, predictor.beta_ahead_m)
    except ValueError as e:
        raise ValueError(f"predictor: {cfg.predictor} predicts the cumulants {list(predictor.cumulants)} "
                         f"(beta_ahead_m {predictor.beta_ahead_m}): {e}") from None
    names = predictor.names()
    t0 = time.perf_counter()
    laps = [_evaluate_lap(cfg, predictor, tau, road, direction)
            for road, direction in tqdm(grid, desc="laps", disable=not cfg.progress)]
    horizon, tail = laps[0][2].horizon, laps[0][2].tail
    scopes: dict = {}
    for key in ["all", "train", "test", "test-D", *[lap.name for lap, *_ in laps],
                *dict.fromkeys(lap.road for lap, *_ in laps)]:
        sel = [x for x in laps if key in ("all", x[1], x[0].name, x[0].road)]
        if not sel or key in scopes:
            continue
        scopes[key] = prediction_metrics(np.concatenate([x[3] for x in sel]),
                                         np.concatenate([x[2].mean for x in sel]),
                                         np.concatenate([x[2].se for x in sel]), names)
    _write_states(out / "states.csv", laps, names)
    _write_metrics(out / "metrics.csv", scopes)
    result = {"predictor": predictor.path, "predictions": names, "gammas": predictor.gammas,
              "cumulants": list(predictor.cumulants), "beta_ahead_m": predictor.beta_ahead_m,
              "n_rollouts": int(cfg.n_rollouts), "horizon_steps": int(horizon),
              "truncation_bound": dict(zip(names, map(float, tail))),
              "tau_std": list(map(float, cfg.tau_std)), "tau_dims": [int(d) for d in cfg.tau_dims],
              "scale_cumulant": bool(cfg.scale_cumulant),
              "terminate_off_lane": bool(cfg.terminate_off_lane),
              "n_states": int(sum(len(x[0].states) for x in laps)),
              "seconds": time.perf_counter() - t0, "scopes": scopes}
    if cfg.plots:
        for lap, group, truth, pred in _laps_to_plot(laps, cfg.plot_laps):
            lap_figure(lap, truth, pred, names, out / f"lap_{lap.name}.png", group=group)
        scatter_figure([(g, tr.mean, p) for _, g, tr, p in laps], names, out / "scatter.png")
    # written last, through a temporary file: its presence marks a complete run
    tmp = out / "metrics.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(out / "metrics.json")
    return result

