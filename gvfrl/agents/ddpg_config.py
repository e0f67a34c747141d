"""Hydra schema of the online TORCS-like agents: GVF-DDPG and the DDPG baselines.

Every ``conf/algo/*.yaml`` of this family starts with ``defaults: [ddpg_schema, _self_]``;
:func:`register_configs` stores :class:`DDPGAlgoConfig` as ``algo/ddpg_schema`` in Hydra's
ConfigStore, so a misspelt key or a wrong type fails at composition with the key's name.

Sources: [paper] = appendix section B (TORCS) and Algorithm 1, [choice] = ours (docs/ddpg.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from ..gvf.learner import GVFLearnerConfig
from ..gvf.policies import check_dims
from ..objectives.precision import PRECISIONS

__all__ = ["DDPGAlgoConfig", "AGENTS", "PSI_MODES", "register_configs", "check_algo_config"]

#: The agent families: GVF-DDPG (psi state), DDPG on pixels, DDPG on pixels + [alpha, beta].
AGENTS = ("gvf_ddpg", "ddpg_image", "ddpg_lowdim")
#: When psi is computed for the DDPG update (GVF-DDPG only).
PSI_MODES = ("recompute", "stored")


@dataclass
class DDPGAlgoConfig(GVFLearnerConfig):
    """Hyperparameters of :func:`gvfrl.agents.ddpg_trainer.train`.

    The GVF learner's fields (:class:`gvfrl.gvf.learner.GVFLearnerConfig`: gammas, cumulants,
    correction, scale_cumulant, tau_std, tau_dims, eta_low/high, g_min, rho_range, lr_gvf, lr_behavior,
    light, channels_last, fused_adam, fuse_next, precision) are the same names as the offline
    ``algo.gvf`` section's, with the TORCS defaults below.

    Attributes:
        name: run label used in logs and plots (e.g. "gvf_ddpg", "gvf_ddpg_myopic").
        agent: "gvf_ddpg" | "ddpg_image" | "ddpg_lowdim".
        gammas: GVF discounts [paper: 0.0, 0.5, 0.9, 0.95, 0.97; the appendix also says
            "8 predictions", contradicting itself: the five are the default].
        cumulants: info fields forming the cumulant [paper: alpha, beta].
        scale_cumulant: multiply the cumulant by (1 - gamma) [choice].
        tau_std: std of the target policy tau = N(last_action, std^2), in action units
            ([-1, 1]) [choice; the paper does not state tau].
        tau_dims: the action dimensions tau sets, the others follow the behavior (the
            offline ``algo.gvf.tau_dims``) [choice: both].
        eta_low, eta_high: the uniform proposal eta of the discriminator [choice: the action box].
        g_min, rho_range: discriminator clamp and rho clipping [choice].
        psi_mode: "recompute" (psi of s and s' from the current predictor at sample time,
            default) or "stored" (psi computed by the predictor when the transition was
            collected and stored in the buffer) [choice].
        total_frames: environment steps of the run.
        warmup: transitions collected (with the exploring actor) before the first update
            [paper: 10k].
        capacity: replay capacity [paper: 100k].
        batch_size: minibatch size of every update [choice: 128, as the Jackal].
        frames_per_batch: env steps per collector iteration; ``updates_per_frame`` updates
            per env step follow each iteration [paper: 1 and 1].
        updates_per_frame: the update-to-data ratio: updates of each network per env step
            [paper: 1]. A fraction (e.g. 0.25) is allowed when ``frames_per_batch *
            updates_per_frame`` is a whole number: that many updates follow each collector
            iteration (``+experiment=torcs_long``: 0.25, more frames for the same CPU time).
        num_envs: TORCS-like envs stepped together in the training process as one batched
            TorchRL env (:class:`gvfrl.envs.BatchedGymEnv`; the policy runs on a batch of
            ``num_envs`` observations); ``frames_per_batch`` must be a multiple of it. Each
            env samples its own training tracks (eq. 15) [paper: 1, one TORCS; speed].
        gamma: DDPG discount [choice: 0.99, not printed].
        lr_actor, lr_critic, lr_gvf, lr_behavior: Adam learning rates [paper: 1e-6, 1e-4,
            1e-4, 1e-4].
        target_update_rate: soft-update rate of the actor and critic targets [paper: 0.001,
            the paper's "tau"; renamed from ``target_tau``, which now names its new name].
        hidden: actor/critic fully connected sizes [choice: 256-256; Figs. 20-22 not printed].
        ou_theta, ou_sigma, ou_dt: Ornstein-Uhlenbeck exploration [paper: 1.0, 0.1, 0.01].
        light: light conv channels (8, 16, 16, 32) instead of paper-sized [choice, CPU].
        channels_last: NHWC convolutions [speed].
        fused_adam: fused/foreach Adam [speed].
        precision: "fp32" (default) or "bf16": the convolutions (GVF predictor and
            discriminator; DDPG-Image/LowDim actor and critic encoders) under bfloat16 autocast,
            weights, optimizers and loss arithmetic in float32 [speed: AMX CPUs].
        share_uniform_batch: the behavior and the DDPG updates use the same uniformly drawn
            batch [choice, saves one sampling per step].
        eval_every: frames between evaluations on the test tracks (0 = only at the end).
        eval_max_steps: length limit of one evaluation episode (10 Hz steps) [choice].
        eval_roads: tracks of the periodic evaluation; None = ``env.test_roads``.
        log_every: frames between CSV rows of the training diagnostics.
        checkpoint_every: frames between checkpoints (0 = only at the end).
        checkpoint_replay: store the replay content in checkpoints (exact resume); without
            it a resumed run refills the buffer for ``warmup`` frames [choice].
        torch_threads: torch intra-op threads [choice: 1; on a shared 2-core machine two
            threads oversubscribe and run 10-50x slower]; 0 = torch's default.
    """

    name: str = "gvf_ddpg"
    agent: str = "gvf_ddpg"
    gammas: list = field(default_factory=lambda: [0.0, 0.5, 0.9, 0.95, 0.97])
    cumulants: list = field(default_factory=lambda: ["alpha", "beta"])
    scale_cumulant: bool = True
    tau_std: list = field(default_factory=lambda: [0.1, 0.1])
    tau_dims: list = field(default_factory=lambda: [0, 1])
    eta_low: list = field(default_factory=lambda: [-1.0, -1.0])
    eta_high: list = field(default_factory=lambda: [1.0, 1.0])
    g_min: float = 1e-3
    rho_range: list = field(default_factory=lambda: [0.0, 100.0])
    psi_mode: str = "recompute"
    total_frames: int = 1_000_000
    warmup: int = 10_000
    capacity: int = 100_000
    batch_size: int = 128
    frames_per_batch: int = 1
    updates_per_frame: float = 1.0
    num_envs: int = 1
    gamma: float = 0.99
    lr_actor: float = 1e-6
    lr_critic: float = 1e-4
    lr_gvf: float = 1e-4
    lr_behavior: float = 1e-4
    target_update_rate: float = 0.001
    hidden: list = field(default_factory=lambda: [256, 256])
    ou_theta: float = 1.0
    ou_sigma: float = 0.1
    ou_dt: float = 0.01
    light: bool = False
    channels_last: bool = True
    fused_adam: bool = True
    precision: str = "fp32"
    share_uniform_batch: bool = True
    eval_every: int = 10_000
    eval_max_steps: int = 300
    eval_roads: Optional[list] = None
    log_every: int = 100
    checkpoint_every: int = 10_000
    checkpoint_replay: bool = True
    torch_threads: int = 1
    target_tau: Optional[Any] = None  # renamed: target_update_rate (set: a named error)


def check_algo_config(cfg) -> None:
    """Raises a ValueError naming ``algo.<field>`` and its value when a setting is invalid."""
    def bad(name, why):
        raise ValueError(f"algo.{name} = {getattr(cfg, name)!r}: {why}")

    if getattr(cfg, "target_tau", None) is not None:
        raise ValueError("algo.target_tau was renamed: use algo.target_update_rate")
    if cfg.agent not in AGENTS:
        bad("agent", f"must be one of {AGENTS}")
    if cfg.psi_mode not in PSI_MODES:
        bad("psi_mode", f"must be one of {PSI_MODES}")
    if cfg.precision not in PRECISIONS:
        bad("precision", f"must be one of {sorted(PRECISIONS)}")
    if not cfg.gammas or not all(0.0 <= float(g) < 1.0 for g in cfg.gammas):
        bad("gammas", "must be a non-empty list of values in [0, 1)")
    if len(cfg.cumulants) < 1:
        bad("cumulants", "must name at least one info field")
    for name in ("total_frames", "capacity", "frames_per_batch", "num_envs", "log_every"):
        if int(getattr(cfg, name)) < 1:
            bad(name, "must be >= 1")
    per_batch = float(cfg.frames_per_batch) * float(cfg.updates_per_frame)
    if float(cfg.updates_per_frame) <= 0 or per_batch < 1 or abs(per_batch - round(per_batch)) > 1e-9:
        bad("updates_per_frame", f"must be > 0 with frames_per_batch ({cfg.frames_per_batch}) x updates_per_frame "
            f"a whole number >= 1 (the updates after each collector iteration), got {per_batch:g}")
    if int(cfg.frames_per_batch) % int(cfg.num_envs):
        bad("frames_per_batch", f"must be a multiple of algo.num_envs ({cfg.num_envs}): each collector "
            "iteration steps every env the same number of times")
    if cfg.batch_size < 2:
        bad("batch_size", "must be >= 2")
    if not cfg.batch_size <= cfg.warmup <= cfg.capacity:
        bad("warmup", f"must satisfy batch_size ({cfg.batch_size}) <= warmup <= capacity ({cfg.capacity})")
    for name in ("lr_actor", "lr_critic", "lr_gvf", "lr_behavior", "ou_dt"):
        if float(getattr(cfg, name)) <= 0:
            bad(name, "must be > 0")
    if not 0.0 < cfg.target_update_rate <= 1.0:
        bad("target_update_rate", "must lie in (0, 1]")
    if cfg.correction not in ("resampling", "weighting", "none"):
        bad("correction", "must be resampling, weighting or none")
    if not 0.0 <= cfg.gamma < 1.0:
        bad("gamma", "must lie in [0, 1)")
    if cfg.ou_theta < 0 or cfg.ou_sigma < 0:
        bad("ou_sigma" if cfg.ou_sigma < 0 else "ou_theta", "must be >= 0")
    if len(cfg.tau_std) != 2 or min(cfg.tau_std) <= 0:
        bad("tau_std", "must be two positive values")
    try:
        check_dims(cfg.tau_dims, 2, "tau_dims")
    except ValueError as err:
        bad("tau_dims", str(err).split(": ", 1)[1])
    if len(cfg.eta_low) != 2 or len(cfg.eta_high) != 2 or any(h <= l for l, h in zip(cfg.eta_low, cfg.eta_high)):
        bad("eta_high", f"must be two values above eta_low {list(cfg.eta_low)}")
    if not cfg.hidden or min(cfg.hidden) < 1:
        bad("hidden", "must be a non-empty list of positive sizes")
    for name in ("eval_every", "checkpoint_every", "eval_max_steps", "torch_threads"):
        if int(getattr(cfg, name)) < 0:
            bad(name, "must be >= 0")


_REGISTERED = False


def register_configs(cs=None):
    """Stores :class:`DDPGAlgoConfig` as group "algo", name "ddpg_schema" (idempotent).

    Args:
        cs: a Hydra ``ConfigStore`` (default: ``ConfigStore.instance()``).
    """
    global _REGISTERED
    from hydra.core.config_store import ConfigStore
    cs = cs or ConfigStore.instance()
    if not _REGISTERED or cs is not ConfigStore.instance():
        cs.store(group="algo", name="ddpg_schema", node=DDPGAlgoConfig)
        _REGISTERED = True
    return cs
