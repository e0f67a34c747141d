"""Driving policies for closed-loop evaluation: one protocol, adapters, and a registry.

A :class:`DrivingPolicy` is reset with the environment at the start of a run and asked for an
action ``[steer (rad), target speed (m/s)]`` from each observation and info dict. Adapters:

* :class:`PurePursuitPolicy`: :class:`gvfrl.sim.controllers.PurePursuit` on the (optionally
  noisy) pose from ``info["pose"]``: an oracle reference with access to localization.
* :class:`MPCPolicy`: the MPC baseline of ``gvfrl.control.mpc`` on the pose a LIDAR
  scan-matching localization delivers (:func:`localization_from_config`: irregular scans
  below 10 Hz, a repeatable map error, :class:`LocalizationNoise` per scan, latency), with a
  model not calibrated for the carpet's slip unless ``calibrate_slip``.
* :class:`TensorDictPolicy`: any TorchRL actor (a TensorDictModule reading ``pixels``,
  ``speed``, ``last_action`` with batch size 1 and writing ``action``), e.g. a GVF-BCQ or
  E2E-BCQ actor; it sees only the observation, never the pose.

:func:`make_policy` builds one from ``cfg.policy`` keyed by ``cfg.policy.name``; new kinds are
added with :func:`register_policy`.
"""

from __future__ import annotations

import importlib
import inspect
import math
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "DrivingPolicy",
    "LocalizationNoise",
    "localization_from_config",
    "PurePursuitPolicy",
    "MPCPolicy",
    "mpc_controller",
    "TensorDictPolicy",
    "POLICY_REGISTRY",
    "register_policy",
    "make_policy",
]


@runtime_checkable
class DrivingPolicy(Protocol):
    """What the evaluation runner drives with."""

    def reset(self, env) -> None:
        """Prepare for a new run on ``env`` (called after ``env.reset``)."""

    def act(self, obs: dict, info: dict) -> np.ndarray:
        """Action ``[steer rad, target speed m/s]`` (float32, shape (2,)) for this step."""


class LocalizationNoise:
    """AMCL-like pose error: a slowly varying bias plus white jitter, per axis (x, y, yaw).

    The bias is a first-order Gauss-Markov process, ``b_{k+1} = phi b_k + sqrt(1 - phi^2)
    sigma w_k`` with ``phi = exp(-dt / tau)`` and w_k ~ N(0, 1), started from its stationary
    law N(0, sigma^2); the jitter is N(0, jitter^2) drawn anew each step. Stationary error
    standard deviation: sqrt(sigma^2 + jitter^2). Lengths m, angles rad, dt and tau s.

    Args:
        bias_std, bias_tau_s, jitter_std: position error parameters (m, s, m).
        yaw_bias_std, yaw_jitter_std: heading error parameters (rad); the yaw bias shares tau.
        dt: control period (s).
        seed: seed of the error's own random stream (independent of the simulator's).
        enabled: False returns the true pose.
    """

    def __init__(self, bias_std: float = 0.04, bias_tau_s: float = 5.0, jitter_std: float = 0.02,
                 yaw_bias_std: float = 0.03, yaw_jitter_std: float = 0.01, dt: float = 0.1,
                 seed: int = 0, enabled: bool = True):
        for name, v in (("bias_std", bias_std), ("jitter_std", jitter_std),
                        ("yaw_bias_std", yaw_bias_std), ("yaw_jitter_std", yaw_jitter_std)):
            if v < 0:
                raise ValueError(f"LocalizationNoise: {name} must be >= 0, got {v}")
        if bias_tau_s <= 0 or dt <= 0:
            raise ValueError(f"LocalizationNoise: bias_tau_s and dt must be > 0, got "
                             f"{bias_tau_s}, {dt}")
        self.sigma = np.array([bias_std, bias_std, yaw_bias_std], np.float64)
        self.jitter = np.array([jitter_std, jitter_std, yaw_jitter_std], np.float64)
        self.phi = math.exp(-dt / bias_tau_s)
        self.seed = int(seed)
        self.enabled = bool(enabled)
        self.reset()

    @classmethod
    def from_config(cls, cfg, dt: float, seed: int) -> "LocalizationNoise":
        """Build from a :class:`~gvfrl.evaluation.config.LocalizationNoiseConfig` (only its
        per-scan error; :func:`localization_from_config` builds the whole sensor)."""
        return cls(cfg.bias_std, cfg.bias_tau_s, cfg.jitter_std, cfg.yaw_bias_std,
                   cfg.yaw_jitter_std, dt=dt, seed=seed, enabled=cfg.enabled)

    def reset(self, seed: int | None = None) -> None:
        """Restart the error process (same seed: the same error sequence)."""
        if seed is not None:
            self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.bias = self.sigma * self.rng.standard_normal(3)

    def __call__(self, pose) -> np.ndarray:
        """The measured pose (x m, y m, yaw rad) for the true ``pose``; advances the bias."""
        pose = np.asarray(pose, np.float64).reshape(3)
        if not self.enabled:
            return pose.copy()
        est = pose + self.bias + self.jitter * self.rng.standard_normal(3)
        est[2] = (est[2] + math.pi) % (2 * math.pi) - math.pi
        self.bias = (self.phi * self.bias
                     + math.sqrt(1.0 - self.phi ** 2) * self.sigma * self.rng.standard_normal(3))
        return est


def _pair(cfg, name: str):
    v = getattr(cfg, name)
    if v is None:
        return None
    v = list(v)
    if len(v) != 2:
        raise ValueError(f"localization.{name}: expected [min, max] seconds, got {v}")
    return float(v[0]), float(v[1])


def localization_from_config(cfg, dt: float, seed: int, map_name: str):
    """The localization a controller receives, from a
    :class:`~gvfrl.evaluation.config.LocalizationNoiseConfig`: None when disabled (the true
    pose); a :class:`LocalizationNoise` alone when scans are synchronous, instant and the map
    exact (the idealised sensor); else a :class:`gvfrl.sim.localization.ScanMatchLocalization`
    with the map error of ``map_name``, a :class:`LocalizationNoise` per scan (its bias
    advancing per scan), the scan intervals and the latency."""
    if not cfg.enabled:
        return None
    from gvfrl.sim.localization import MapError, ScanMatchLocalization
    interval, latency = _pair(cfg, "update_interval_s"), _pair(cfg, "latency_s")
    if latency is None:
        raise ValueError("localization.latency_s: expected [min, max] seconds, got null")
    map_std = (cfg.map_error_std, cfg.map_error_yaw_std)
    if interval is None and latency == (0.0, 0.0) and not any(map_std):
        return LocalizationNoise.from_config(cfg, dt, seed)
    scan_dt = dt if interval is None else 0.5 * (interval[0] + interval[1])
    per_scan = LocalizationNoise.from_config(cfg, scan_dt, seed)
    map_error = (MapError.for_map(map_name, cfg.map_error_std, cfg.map_error_yaw_std,
                                  cfg.map_error_length_m) if any(map_std) else None)
    try:
        return ScanMatchLocalization(dt, interval, latency, map_error, per_scan, seed)
    except ValueError as err:
        raise ValueError(f"localization: {err}") from None


class PurePursuitPolicy:
    """Pure pursuit along ``env.road`` (the centre waypoints in the driving direction).

    Args:
        lookahead: m; speed: commanded m/s (None = ``env.max_speed``).
        noise: optional :class:`LocalizationNoise` applied to ``info["pose"]``.
    """

    def __init__(self, lookahead: float = 0.35, speed: float | None = None,
                 noise: LocalizationNoise | None = None):
        if lookahead <= 0:
            raise ValueError(f"PurePursuitPolicy: lookahead must be > 0 m, got {lookahead}")
        self.lookahead, self.speed, self.noise = float(lookahead), speed, noise
        self.controller = None

    def reset(self, env) -> None:
        from gvfrl.sim.controllers import PurePursuit
        speed = float(env.max_speed if self.speed is None else self.speed)
        self.controller = PurePursuit(env.road.points, lookahead=self.lookahead, speed=speed)
        if self.noise is not None:
            self.noise.reset()

    def act(self, obs: dict, info: dict) -> np.ndarray:
        if self.controller is None:
            raise RuntimeError("PurePursuitPolicy.act called before reset(env)")
        pose = info["pose"] if self.noise is None else self.noise(info["pose"])
        return self.controller.act(float(pose[0]), float(pose[1]), float(pose[2]))


class MPCPolicy:
    """The MPC baseline on a localized pose.

    Args:
        noise: the localization (a callable pose -> received pose with ``reset()``:
            :class:`LocalizationNoise` or :class:`gvfrl.sim.localization.ScanMatchLocalization`;
            None = the true pose).
        speed: reference speed (m/s), None = ``env.max_speed``.
        options: keyword arguments of the controller (for
            :class:`gvfrl.control.mpc.MPCController`: horizon, min_spacing, downsample,
            preview, weights (a dict of :class:`~gvfrl.control.mpc.MPCWeights` fields), ...).
        factory: builds the controller as ``factory(waypoints, speed, **options)``; the
            controller maps a pose array (x, y, yaw) to ``[steer, target speed]`` when called
            and may have ``reset()``. None = :class:`gvfrl.control.mpc.MPCController`.
        calibrate_slip: scale the model's steering -> yaw-rate gain (and yaw-rate limit) by
            ``1 - slip`` of the floor at the reference speed, as a model identified on that
            carpet at that speed would (the idealised MPC); False (default) = the nominal
            unicycle, 2.0 rad/s per rad, as the appendix's MPC ("inaccurate modeling of the
            steering characteristics on carpet floors").
    """

    def __init__(self, noise=None, speed: float | None = None,
                 options: dict | None = None, factory: Callable | None = None,
                 calibrate_slip: bool = False):
        self.noise, self.speed = noise, speed
        self.calibrate_slip = calibrate_slip
        self.options = dict(options or {})
        self.factory = factory
        self.controller = None

    def reset(self, env) -> None:
        factory = self.factory if self.factory is not None else mpc_controller
        speed = float(env.max_speed if self.speed is None else self.speed)
        options = dict(self.options)
        if self.calibrate_slip and self.factory is None:
            # the MPC's unicycle model is identified on the floor it drives, at its reference
            # speed: the simulated Jackal loses ``slip(v)`` of the commanded yaw rate there
            # (gvfrl.sim.vehicles.Jackal.slip)
            keep = 1.0 - env.sim.vehicle.slip(speed)
            options["yaw_rate_per_steer"] = options.get("yaw_rate_per_steer", 2.0) * keep
            if "max_yaw_rate" in options:
                options["max_yaw_rate"] = options["max_yaw_rate"] * keep
        self.controller = factory(np.asarray(env.road.points), speed, **options)
        if callable(getattr(self.controller, "reset", None)):
            self.controller.reset()
        if self.noise is not None:
            self.noise.reset()

    def act(self, obs: dict, info: dict) -> np.ndarray:
        if self.controller is None:
            raise RuntimeError("MPCPolicy.act called before reset(env)")
        pose = np.asarray(info["pose"], np.float64)
        pose = pose if self.noise is None else self.noise(pose)
        return np.asarray(self.controller(pose), np.float32).reshape(2)


def mpc_controller(waypoints, speed: float, **options):
    """:class:`gvfrl.control.mpc.MPCController` for ``waypoints`` at reference ``speed`` m/s.

    ``options`` are its keyword arguments; ``weights`` may be a dict of MPCWeights fields and
    ``speed_bounds`` a list (as they come from YAML).
    """
    try:
        from gvfrl.control.mpc import MPCController, MPCWeights
    except ImportError as err:
        raise ImportError(f"policy mpc: gvfrl.control.mpc is not available ({err})") from err
    opts = dict(options)
    if isinstance(opts.get("weights"), dict):
        try:
            opts["weights"] = MPCWeights(**opts["weights"])
        except TypeError as err:
            raise ValueError(f"policy.options.weights: {err}") from None
    if "speed_bounds" in opts:
        opts["speed_bounds"] = tuple(opts["speed_bounds"])
    # check the option names against the constructor, so that a TypeError raised inside the
    # controller is not reported as a bad option
    params = inspect.signature(MPCController).parameters
    unknown = sorted(set(opts) - set(params) - {"waypoints", "target_speed"})
    if unknown:
        raise ValueError(f"policy.options: unknown MPC option(s) {unknown}; valid: "
                         f"{sorted(k for k in params if k not in ('waypoints', 'target_speed'))}")
    return MPCController(waypoints, target_speed=speed, **opts)


class LowDimSource:
    """``lowdim`` = [alpha, beta] for a policy that reads it (the oracle, ``algo=lowdim_bcq``):
    the simulator's values (``noise`` None), or those of the localized pose that a
    ``noise`` (:func:`localization_from_config`) returns, on the road in the driving direction
    (as the MPC sees the road)."""

    def __init__(self, noise=None, keys=("alpha", "beta"), beta_ahead_m: float = 0.0):
        keys = tuple(str(k) for k in keys)
        bad = [k for k in keys if k not in ("alpha", "beta", "beta_ahead")]
        if bad or len(keys) != 2:
            raise ValueError(f"lowdim keys {list(keys)}: two of alpha, beta, beta_ahead")
        if "beta_ahead" in keys and not beta_ahead_m > 0:
            raise ValueError(f"lowdim keys {list(keys)}: beta_ahead needs its distance (> 0 m), got {beta_ahead_m}")
        self.noise, self.road, self.keys, self.beta_ahead_m = noise, None, keys, float(beta_ahead_m)

    def reset(self, env) -> None:
        self.road = env.road
        if self.noise is not None:
            self.noise.reset()

    def __call__(self, info: dict, obs: dict | None = None) -> np.ndarray:
        if self.noise is None and self.keys == ("alpha", "beta"):
            return np.array([info["alpha"], info["beta"]], np.float32)
        if self.road is None:
            raise RuntimeError("LowDimSource called before reset(env)")
        if self.noise is None:
            pose = np.asarray(info["pose"], np.float64)
            labels = {"alpha": info["alpha"], "beta": info["beta"], "s": info["s"]}
        else:
            pose = self.noise(np.asarray(info["pose"], np.float64))
            q = self.road.query(pose[None, :2], pose[None, 2])
            labels = {"alpha": q.alpha[0], "beta": q.beta[0], "s": q.s[0]}
        if "beta_ahead" in self.keys:
            from ..bags.labels import beta_ahead
            labels["beta_ahead"] = beta_ahead(self.road, [labels["s"]], [pose[2]], self.beta_ahead_m)[0]
        return np.array([labels[k] for k in self.keys], np.float32)


class PredictedLowDim:
    """``lowdim`` = [alpha@0, beta@0] of a GVF predictor on the camera image: the oracle
    (``algo=lowdim_bcq``, trained on the true alpha and beta) driven by predictions instead
    (``policy.lowdim_predictor``), to tell how accurate gamma-0 predictions must be for it.
    The predictor's frames (``frame_lags``) are stacked since the run's reset."""

    def __init__(self, predictor, keys=("alpha", "beta")):
        from ..data.frames import FrameStack
        names = predictor.names()
        want = [f"{k}@0" for k in keys]  # the oracle's two labels, predicted at gamma 0
        missing = [n for n in want if n not in names]
        if missing:
            raise ValueError(f"policy.lowdim_predictor: {predictor.path} has no {missing} "
                             f"(its predictions: {names}); it needs gamma 0 of the oracle's labels")
        self.predictor, self.cols = predictor, [names.index(n) for n in want]
        self.frames = FrameStack(predictor.frame_lags)

    def reset(self, env) -> None:
        self.frames.reset()

    def __call__(self, info: dict, obs: dict | None = None) -> np.ndarray:
        from .predictions import predict
        if obs is None:
            raise ValueError("PredictedLowDim reads the observation: call it with obs")
        x = {"pixels": self.frames.push(np.asarray(obs["pixels"], np.uint8))[None],
             "speed": np.asarray(obs["speed"], np.float32).reshape(1, 1),
             "last_action": np.asarray(obs["last_action"], np.float32).reshape(1, 2)}
        return predict(self.predictor, x)[0, self.cols].astype(np.float32)


class MixedLowDim:
    """``lowdim`` with some of the oracle's labels predicted (a :class:`PredictedLowDim`) and
    the others the simulator's (a :class:`LowDimSource`): which prediction's errors the oracle
    cannot drive through (``policy.lowdim_predicted``). The predictor reads every frame, so its
    frame stack is the one it would have alone."""

    def __init__(self, predicted: PredictedLowDim, truth: LowDimSource, from_predictor):
        self.predicted, self.truth = predicted, truth
        self.mask = np.asarray(from_predictor, bool)

    def reset(self, env) -> None:
        self.predicted.reset(env)
        self.truth.reset(env)

    def __call__(self, info: dict, obs: dict | None = None) -> np.ndarray:
        return np.where(self.mask, self.predicted(info, obs), self.truth(info, obs)).astype(np.float32)


class TensorDictPolicy:
    """Adapter for a TorchRL actor: observation dict -> TensorDict (batch [1]) -> ``action``.

    The input TensorDict holds ``pixels`` uint8 (1, 1, H, W), ``speed`` float32 (1, 1) and
    ``last_action`` float32 (1, 2) (docs/conventions.md), and ``lowdim`` (1, 2) = [alpha, beta]
    from ``lowdim`` (a :class:`LowDimSource`) when given; the module writes ``action_key``
    ((1, 2) or (2,)). Runs under ``torch.no_grad`` in deterministic exploration mode. A module
    with ``frame_lags`` other than ``(0,)`` (a policy file's, :func:`gvfrl.agents.offline.load_policy`)
    reads ``pixels`` (1, len(frame_lags), H, W): the frames since the run's reset, stacked by a
    :class:`gvfrl.data.frames.FrameStack` as the dataset's rows are.

    Args:
        module: the actor (TensorDictModuleBase or any callable taking and returning a
            TensorDict); its ``reset()`` is called at each run start if it has one.
        device: torch device of the actor.
        action_key: key of the action written by the module.
        seed: torch seed set at each reset (stochastic actors such as BCQ's sampler).
    """

    KEYS = ("pixels", "speed", "last_action")

    def __init__(self, module, device: str = "cpu", action_key: Any = "action", seed: int = 0,
                 lowdim: LowDimSource | None = None):
        self.module, self.device, self.action_key, self.seed = module, device, action_key, seed
        self.lowdim = lowdim
        from ..data.frames import FrameStack, check_frame_lags
        lags = check_frame_lags(getattr(module, "frame_lags", (0,)), "the policy's frame_lags")
        self.frames = FrameStack(lags) if lags != (0,) else None

    def reset(self, env) -> None:
        import torch
        torch.manual_seed(self.seed)
        if self.lowdim is not None:
            self.lowdim.reset(env)
        if self.frames is not None:
            self.frames.reset()
        if hasattr(self.module, "eval"):
            self.module.eval()
        if callable(getattr(self.module, "reset", None)):
            self.module.reset()

    def to_tensordict(self, obs: dict, info: dict | None = None):
        """The batch-of-one TensorDict the actor reads."""
        import torch
        from tensordict import TensorDict
        missing = [k for k in self.KEYS if k not in obs]
        if missing:
            raise KeyError(f"TensorDictPolicy: observation lacks {missing}")
        pixels = np.asarray(obs["pixels"], np.uint8)
        if self.frames is not None:
            pixels = self.frames.push(pixels)
        data = {"pixels": torch.as_tensor(pixels)[None],
                "speed": torch.as_tensor(np.asarray(obs["speed"], np.float32)).reshape(1, 1),
                "last_action": torch.as_tensor(np.asarray(obs["last_action"],
                                                          np.float32)).reshape(1, 2)}
        if self.lowdim is not None:
            data["lowdim"] = torch.as_tensor(self.lowdim(info, obs)).reshape(1, 2)
        return TensorDict(data, batch_size=[1], device=self.device)

    def act(self, obs: dict, info: dict) -> np.ndarray:
        import torch
        from torchrl.envs.utils import ExplorationType, set_exploration_type
        td = self.to_tensordict(obs, info)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = self.module(td)
        out = td if out is None else out
        if self.action_key not in out.keys(include_nested=True):
            raise KeyError(f"TensorDictPolicy: the actor wrote no {self.action_key!r} "
                           f"(keys: {list(out.keys(True))})")
        a = out.get(self.action_key).detach().to("cpu", torch.float32).numpy().reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"TensorDictPolicy: action must hold 2 values "
                             f"[steer, target speed], got shape {a.shape}")
        return a


# ----------------------------------------------------------------------------------------------
# Registry
# ----------------------------------------------------------------------------------------------
POLICY_REGISTRY: dict[str, Callable[..., DrivingPolicy]] = {}


def register_policy(name: str):
    """Decorator: register ``builder(policy_cfg, env, seed) -> DrivingPolicy`` under ``name``."""
    def deco(fn):
        POLICY_REGISTRY[name] = fn
        return fn
    return deco


def _dt(env) -> float:
    return float(getattr(env, "dt", 0.1))


def _map_name(env) -> str:
    return env.sim.world.name


@register_policy("pure_pursuit")
def _build_pure_pursuit(pcfg, env, seed: int) -> DrivingPolicy:
    noise = localization_from_config(pcfg.localization, _dt(env), seed, _map_name(env))
    return PurePursuitPolicy(pcfg.lookahead, pcfg.speed, noise)


@register_policy("mpc")
def _build_mpc(pcfg, env, seed: int) -> DrivingPolicy:
    from omegaconf import OmegaConf
    noise = localization_from_config(pcfg.localization, _dt(env), seed, _map_name(env))
    options = pcfg.options
    options = (OmegaConf.to_container(options, resolve=True) if OmegaConf.is_config(options)
               else dict(options))
    return MPCPolicy(noise, pcfg.speed, options, calibrate_slip=bool(pcfg.calibrate_slip))


def load_checkpoint_module(path: str, loader: str | None, env, device: str,
                           num_samples: int | None = None):
    """The actor module of a checkpoint.

    ``loader`` ("module:function", called as ``function(path, env, device)``) when given;
    otherwise ``torch.load(path)``: a policy file of :func:`gvfrl.agents.offline.save_policy`
    (a dict with ``kind`` "gvf_bcq" / "e2e_bcq") is rebuilt by
    :func:`gvfrl.agents.offline.load_policy` (``num_samples`` BCQ candidates, None = trained
    value); any other pickled callable module is used as is.
    """
    import os

    import torch
    if loader:
        mod_name, _, fn_name = loader.partition(":")
        if not fn_name:
            raise ValueError(f"policy.loader must be 'module:function', got {loader!r}")
        fn = getattr(importlib.import_module(mod_name), fn_name, None)
        if fn is None:
            raise ValueError(f"policy.loader: {mod_name} has no function {fn_name!r}")
        return fn(path, env, device)
    if not os.path.exists(path):
        raise FileNotFoundError(f"policy.path: no checkpoint at {path!r}")
    module = torch.load(path, map_location=device, weights_only=False)
    if isinstance(module, dict) and module.get("kind") in ("gvf_bcq", "e2e_bcq", "lowdim_bcq"):
        # a deployable policy written by gvfrl.agents.offline.save_policy
        from gvfrl.agents.offline import load_policy
        return load_policy(path, num_samples=num_samples).to(device)
    if not callable(module):
        raise TypeError(f"policy.path: {path!r} holds a {type(module).__name__}, not a module; "
                        f"give policy.loader='module:function' for state dicts")
    return module


def get_opt(pcfg, key: str, default=None):
    """``pcfg.<key>`` of a DictConfig, dataclass or dict-like node (``default`` when absent)."""
    return pcfg.get(key, default) if hasattr(pcfg, "get") else getattr(pcfg, key, default)


@register_policy("checkpoint")
def _build_checkpoint(pcfg, env, seed: int) -> DrivingPolicy:
    from ..training.device import resolve_device
    device = str(resolve_device(pcfg.device, "policy.device"))
    module = load_checkpoint_module(pcfg.path, pcfg.loader, env, device, pcfg.num_samples)
    lowdim = None
    if "lowdim" in getattr(module, "in_keys", ()):  # the oracle: alpha, beta from the sim, a localization
        loc, predictor = get_opt(pcfg, "localization"), get_opt(pcfg, "lowdim_predictor")  # or a predictor
        if predictor:
            if loc is not None and loc.enabled:
                raise ValueError("policy.lowdim_predictor and policy.localization.enabled=true both set the "
                                 "oracle's alpha and beta: choose one")
            from .predictions import load_predictor
            keys = tuple(getattr(module, "lowdim_keys", ("alpha", "beta")))
            loaded = load_predictor(predictor, device)
            want, got = float(getattr(module, "beta_ahead_m", 0.0)), loaded.beta_ahead_m
            if "beta_ahead" in keys and got is not None and abs(want - got) > 1e-9:
                raise ValueError(f"policy.lowdim_predictor: {predictor} predicts beta_ahead at {got} m, the oracle "
                                 f"{pcfg.path} was trained on it at {want} m")
            lowdim = PredictedLowDim(loaded, keys)
            part = get_opt(pcfg, "lowdim_predicted")
            if part is not None:
                part = [str(k) for k in part]
                if not part or any(k not in keys for k in part):
                    raise ValueError(f"policy.lowdim_predicted={part}: name one or both of the oracle's labels "
                                     f"{list(keys)} (the others come from the simulator)")
                if set(part) != set(keys):
                    truth = LowDimSource(None, keys, getattr(module, "beta_ahead_m", 0.0))
                    lowdim = MixedLowDim(lowdim, truth, [k in part for k in keys])
        elif get_opt(pcfg, "lowdim_predicted") is not None:
            raise ValueError("policy.lowdim_predicted needs policy.lowdim_predictor (the predictor of those labels)")
        else:
            noise = None if loc is None else localization_from_config(loc, _dt(env), seed, _map_name(env))
            lowdim = LowDimSource(noise, getattr(module, "lowdim_keys", ("alpha", "beta")),
                                  getattr(module, "beta_ahead_m", 0.0))
    elif get_opt(pcfg, "lowdim_predictor") or get_opt(pcfg, "lowdim_predicted") is not None:
        raise ValueError(f"policy.lowdim_predictor / lowdim_predicted: the policy at {pcfg.path} does not read "
                         "lowdim (only the oracle, algo=lowdim_bcq, does)")
    return TensorDictPolicy(module, device, pcfg.action_key, seed, lowdim=lowdim)


def make_policy(cfg, env, seed: int = 0) -> DrivingPolicy:
    """The policy of ``cfg.policy`` (keyed by ``cfg.policy.name``) for ``env``.

    Args:
        cfg: the evaluation config (or anything with a ``policy`` node).
        env: the JackalLaneEnv the policy will drive.
        seed: seed of the policy's own randomness (localization error, torch sampling).
    """
    pcfg = cfg.policy
    name = pcfg.get("name") if hasattr(pcfg, "get") else getattr(pcfg, "name", None)
    if name not in POLICY_REGISTRY:
        raise ValueError(f"policy.name: unknown policy {name!r}; known: "
                         f"{sorted(POLICY_REGISTRY)}")
    return POLICY_REGISTRY[name](pcfg, env, seed)
