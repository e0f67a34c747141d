"""Offline driving agents from a processed bag dataset: GVF-BCQ and E2E-BCQ.

GVF-BCQ (the paper's method): after the GVFs are trained (:class:`gvfrl.gvf.GVFTrainer`),
the frozen predictor computes psi = [phi, last steer, last target speed, speed] for every
dataset row (and its mirror image, the flip augmentation), and BCQ learns on psi with fully
connected networks. E2E-BCQ (the baseline): BCQ whose VAE, critics and actor share the
Fig. 10 image feature extractor and learn from pixels.

Reward of the transition (t -> t+1): ``r = v_{t+1} (cos beta_{t+1} - |alpha_{t+1}|)`` (m/s;
the Jackal reward, docs/method.md). The data never ends in a true terminal (a segment break
is not a terminal): BCQ bootstraps through every transition.

Both trainers checkpoint (models, optimizer, step, RNG, sampler generator) and resume exactly;
a non-finite loss saves a checkpoint and raises :class:`NonFiniteLossError`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from ..objectives.target_update import FusedSoftUpdate
from torchrl.record.loggers import CSVLogger
from tqdm.auto import tqdm

from ..data.replay import OfflineReplay
from ..gvf.trainer import NonFiniteLossError
from ..training_utils import (flush_csv_logger, make_adam, rng_state, save_atomic, set_rng_state,
                              truncate_csv_logs)
from ..modules.networks import (LIGHT_CHANNELS, PAPER_CHANNELS, ImageStateEncoder,
                                PredictiveRepresentation)
from ..objectives.bcq import BCQLoss
from .bcq_networks import make_bcq_networks
from .bcq_policy import BCQPolicy

__all__ = ["BCQTrainConfig", "PsiTable", "ImageTransitions", "BCQTrainer", "jackal_reward",
           "make_e2e_extractor", "save_policy",
           "load_policy"]


@dataclass
class BCQTrainConfig:
    """BCQ hyperparameters. [paper] = appendix, [ref] = Fujimoto's code, [choice] = ours.

    total_updates: BCQ updates [paper: 5M for GVF-BCQ, 10M for E2E-BCQ]; batch_size [paper 128];
    lr [paper 1e-4]; gamma [choice 0.99, ref]; hidden [paper 256]; latent_dim [paper 4];
    kl_weight [paper 0.5]; num_action_samples (target and policy) [ref 10]; lmbda [ref 0.75];
    phi (perturbation range fraction) [ref 0.05]; tau (target update) [ref 0.005];
    action_low/high [paper: steer +-pi/2 rad, speed 0.1..0.6 m/s]; flip [paper];
    light: E2E light extractor [choice]; log_every, checkpoint_every (updates); seed.
    """

    total_updates: int = 5_000_000
    batch_size: int = 128
    lr: float = 1e-4
    gamma: float = 0.99
    hidden: int = 256
    latent_dim: int = 4
    kl_weight: float = 0.5
    num_action_samples: int = 10
    lmbda: float = 0.75
    phi: float = 0.05
    tau: float = 0.005
    action_low: list = field(default_factory=lambda: [-math.pi / 2, 0.1])
    action_high: list = field(default_factory=lambda: [math.pi / 2, 0.6])
    flip: bool = True
    light: bool = False
    log_every: int = 100
    checkpoint_every: int = 10_000
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("total_updates", "batch_size", "hidden", "latent_dim", "num_action_samples",
                     "log_every"):
            if getattr(self, name) < (0 if name == "total_updates" else 1):
                raise ValueError(f"BCQTrainConfig.{name} has an invalid value: {getattr(self, name)!r}")
        if not (self.lr > 0 and 0 <= self.gamma < 1 and 0 < self.tau <= 1):
            raise ValueError(f"BCQTrainConfig: lr {self.lr}, gamma {self.gamma}, tau {self.tau} out of range")


def jackal_reward(speed: torch.Tensor, alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """r = v (cos beta - |alpha|) (m/s)."""
    return speed * (torch.cos(beta) - alpha.abs())


class PsiTable:
    """psi of every dataset row and of its mirror image, computed once by a frozen predictor.

    Virtual index ``v = 2 t + f`` (f = 1: mirrored) as in :class:`~gvfrl.data.OfflineReplay`.
    ``sample(batch)`` draws transitions uniformly over the rows that start one.
    """

    def __init__(self, dataset, predictor: TensorDictModule, *, flip: bool = True,
                 chunk: int = 1024, generator: torch.Generator | None = None,
                 progress: bool = True):
        self.replay = OfflineReplay(dataset, 1, flip=flip)  # used for gather() only
        self.flip = flip
        n = dataset.shape[0]
        rep = PredictiveRepresentation(predictor, frozen=True)
        predictor.eval()
        psis = []
        flips = (False, True) if flip else (False,)
        rows = torch.arange(n)
        with torch.no_grad():
            for f in flips:
                out = []
                it = range(0, n, chunk)
                for i in tqdm(it, desc=f"psi ({'mirrored' if f else 'original'})",
                              disable=not progress, leave=False):
                    r = rows[i:i + chunk]
                    td = self.replay.gather(OfflineReplay.virtual_index(r, f), with_next=False)
                    out.append(rep(td).get("psi"))
                psis.append(torch.cat(out))
        # psi[v] for v = 2 t + f
        self.psi = torch.stack(psis, 1).reshape(n * len(flips), -1) if flip else psis[0]
        self.state_dim = self.psi.shape[-1]
        c = self.replay._cols
        self.action = c["action"].clone()
        self.reward_next = torch.zeros(n)
        self.reward_next[:-1] = jackal_reward(dataset.get("speed")[1:].as_subclass(torch.Tensor),
                                              c["alpha"][1:], c["beta"][1:])
        self.starts = self.replay.transition_rows()
        self.generator = generator or torch.Generator().manual_seed(0)

    def _psi(self, rows, f):
        return self.psi[rows * 2 + f] if self.flip else self.psi[rows]

    def sample(self, batch_size: int) -> TensorDict:
        rows = self.starts[torch.randint(len(self.starts), (batch_size,), generator=self.generator)]
        f = (torch.randint(2, (batch_size,), generator=self.generator) if self.flip
             else torch.zeros(batch_size, dtype=torch.long))
        action = self.action[rows].clone()
        action[:, 0] = torch.where(f.bool(), -action[:, 0], action[:, 0])
        zeros = torch.zeros(batch_size, 1, dtype=torch.bool)
        return TensorDict({
            "psi": self._psi(rows, f), "action": action,
            "next": {"psi": self._psi(rows + 1, f), "reward": self.reward_next[rows].unsqueeze(-1),
                     "done": zeros, "terminated": zeros},
        }, [batch_size])


class ImageTransitions:
    """Uniform transitions with images for E2E-BCQ, gathered from the memory-mapped dataset."""

    def __init__(self, dataset, *, flip: bool = True, generator: torch.Generator | None = None):
        self.replay = OfflineReplay(dataset, 1, flip=flip)
        self.flip = flip
        self.starts = self.replay.transition_rows()
        c = self.replay._cols
        n = dataset.shape[0]
        self.reward_next = torch.zeros(n)
        self.reward_next[:-1] = jackal_reward(dataset.get("speed")[1:].as_subclass(torch.Tensor),
                                              c["alpha"][1:], c["beta"][1:])
        self.generator = generator or torch.Generator().manual_seed(0)

    def sample(self, batch_size: int) -> TensorDict:
        rows = self.starts[torch.randint(len(self.starts), (batch_size,), generator=self.generator)]
        f = (torch.randint(2, (batch_size,), generator=self.generator) if self.flip
             else torch.zeros(batch_size, dtype=torch.long))
        td = self.replay.gather(OfflineReplay.virtual_index(rows, f), with_next=True)
        td.set(("next", "reward"), self.reward_next[rows].unsqueeze(-1))
        del td["next", "cumulant"]
        return td


def make_e2e_extractor(h: int = 60, w: int = 120, light: bool = False) -> TensorDictModule:
    """The Fig. 10 extractor shared by E2E-BCQ's networks: writes ``features``."""
    enc = ImageStateEncoder(h, w, channels=LIGHT_CHANNELS if light else PAPER_CHANNELS)
    return TensorDictModule(enc, in_keys=["pixels", "speed", "last_action"], out_keys=["features"])


class BCQTrainer:
    """Trains a :class:`~gvfrl.objectives.BCQLoss` on batches from ``sampler``.

    Args:
        config: BCQTrainConfig; sampler: object with ``sample(batch_size) -> TensorDict`` and
        a ``generator`` attribute (checkpointed); state_dim: length of the state vector;
        feature_extractor: E2E-BCQ's shared extractor (None for GVF-BCQ, state key ``psi``);
        out_dir: checkpoints (``checkpoint.pt``) and CSV logs (``<out_dir>/bcq/scalars``).
    """

    def __init__(self, config: BCQTrainConfig, sampler, state_dim: int, *,
                 feature_extractor: TensorDictModule | None = None, out_dir=None):
        self.config = config
        self.sampler = sampler
        torch.manual_seed(config.seed)
        low = torch.tensor(config.action_low, dtype=torch.float32)
        high = torch.tensor(config.action_high, dtype=torch.float32)
        self.nets = make_bcq_networks(state_dim, low, high, hidden=config.hidden,
                                      latent_dim=config.latent_dim, action_flexibility=config.phi,
                                      normalize_actions=False)
        self.feature_extractor = feature_extractor
        self.state_key = "psi" if feature_extractor is None else "features"
        self.loss = BCQLoss(self.nets.actor, self.nets.qvalue, self.nets.vae, bounds=(low, high),
                            feature_extractor=feature_extractor,
                            num_action_samples=config.num_action_samples, lmbda=config.lmbda,
                            kl_weight=config.kl_weight)
        self.loss.set_keys(state=self.state_key)
        self.loss.make_value_estimator(gamma=config.gamma)
        self.updater = FusedSoftUpdate(self.loss, tau=config.tau)
        self.optim = make_adam(self.loss.parameters(), config.lr, fused=True)
        self.step = 0
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.logger = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.logger = CSVLogger(exp_name="bcq", log_dir=str(self.out_dir))

    def train_step(self) -> dict[str, float]:
        batch = self.sampler.sample(self.config.batch_size)
        out = self.loss(batch)
        total = out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]
        for k in ("loss_vae", "loss_qvalue", "loss_actor"):
            if not torch.isfinite(out[k]):
                path = self.save_checkpoint(f"nonfinite_step{self.step}.pt") if self.out_dir else None
                raise NonFiniteLossError(f"BCQTrainer: loss term {k!r} is {out[k].item()} at step "
                                         f"{self.step}" + (f"; checkpoint saved to {path}" if path else ""))
        self.optim.zero_grad(set_to_none=True)
        total.backward()
        self.optim.step()
        self.updater.step()
        self.step += 1
        rec = {k: out[k].detach().item() for k in ("loss_vae", "loss_qvalue", "loss_actor", "pred_value")}
        if self.logger is not None and self.step % self.config.log_every == 0:
            for k, v in rec.items():
                self.logger.log_scalar(k, v, self.step)
        return rec

    def train(self, n_updates: int | None = None, progress: bool = False) -> list[dict]:
        cfg = self.config
        end = cfg.total_updates if n_updates is None else self.step + n_updates
        hist = []
        bar = tqdm(total=end, initial=self.step, desc="bcq", disable=not progress)
        while self.step < end:
            hist.append(self.train_step())
            bar.update(1)
            if self.out_dir is not None and cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0:
                self.save_checkpoint()
        bar.close()
        if self.out_dir is not None:
            self.save_checkpoint()
        return hist

    def state_dict(self) -> dict:
        return {"config": dataclasses.asdict(self.config), "step": self.step,
                "loss": self.loss.state_dict(), "optim": self.optim.state_dict(),
                "sampler_rng": self.sampler.generator.get_state(), "rng": rng_state()}

    def load_state_dict(self, state: dict) -> None:
        self.step = int(state["step"])
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        self.sampler.generator.set_state(state["sampler_rng"])
        set_rng_state(state["rng"])

    def save_checkpoint(self, name: str = "checkpoint.pt") -> Path:
        flush_csv_logger(self.logger)
        return save_atomic(self.state_dict(), self.out_dir / name)

    def resume(self) -> bool:
        path = self.out_dir / "checkpoint.pt" if self.out_dir else None
        if path is None or not path.exists():
            return False
        self.load_state_dict(torch.load(path, weights_only=False))
        if self.logger is not None:  # rows a killed run logged after its last checkpoint
            for fd in getattr(self.logger.experiment, "files", {}).values():
                fd.close()
            self.logger.experiment.files = {}
            truncate_csv_logs(self.out_dir / "bcq" / "scalars", self.step)
        return True

    def policy(self, num_samples: int | None = None) -> BCQPolicy:
        """The deployable BCQ policy (reads ``psi`` or, for E2E, the raw observation)."""
        return BCQPolicy(self.nets.actor, self.nets.qvalue, self.nets.vae,
                         num_samples=num_samples or self.config.num_action_samples,
                         state_key=self.state_key, feature_extractor=self.feature_extractor)


# ---------------------------------------------------------------------------------------------
# Saving and loading deployable policies
# ---------------------------------------------------------------------------------------------
def save_policy(path, kind: str, bcq: BCQTrainer, predictor: TensorDictModule | None = None,
                spec: dict | None = None) -> Path:
    """Write a deployable policy: ``kind`` "gvf_bcq" (predictor + BCQ on psi) or "e2e_bcq"."""
    path = Path(path)
    state = {"kind": kind, "bcq_config": dataclasses.asdict(bcq.config), "spec": spec or {},
             "state_dim": bcq.nets.actor.state_dim if hasattr(bcq.nets.actor, "state_dim") else None,
             "actor": bcq.nets.actor.state_dict(), "qvalue": bcq.nets.qvalue.state_dict(),
             "vae": bcq.nets.vae.state_dict(),
             "extractor": None if bcq.feature_extractor is None else bcq.feature_extractor.state_dict(),
             "predictor": None if predictor is None else predictor.state_dict()}
    return save_atomic(state, path)


def load_policy(path, num_samples: int | None = None):
    """Rebuild a policy saved by :func:`save_policy` as a TensorDict module reading
    ``pixels``, ``speed``, ``last_action`` and writing ``action`` ([steer rad, speed m/s])."""
    from ..modules.networks import make_gvf_predictor
    st = torch.load(path, weights_only=False)
    cfg = BCQTrainConfig(**st["bcq_config"])
    spec = st["spec"]
    low = torch.tensor(cfg.action_low, dtype=torch.float32)
    high = torch.tensor(cfg.action_high, dtype=torch.float32)
    h, w = spec.get("image_hw", (60, 120))
    if st["kind"] == "gvf_bcq":
        predictor = make_gvf_predictor(h, w, spec["n_phi"], light=spec.get("light", False))
        predictor.load_state_dict(st["predictor"])
        state_dim, extractor = spec["n_phi"] + 3, None
    elif st["kind"] == "e2e_bcq":
        extractor = make_e2e_extractor(h, w, light=cfg.light)
        extractor.load_state_dict(st["extractor"])
        state_dim, predictor = extractor.module.out_features, None
    else:
        raise ValueError(f"{path}: unknown policy kind {st['kind']!r}")
    nets = make_bcq_networks(state_dim, low, high, hidden=cfg.hidden, latent_dim=cfg.latent_dim,
                             action_flexibility=cfg.phi, normalize_actions=False)
    nets.actor.load_state_dict(st["actor"])
    nets.qvalue.load_state_dict(st["qvalue"])
    nets.vae.load_state_dict(st["vae"])
    pol = BCQPolicy(nets.actor, nets.qvalue, nets.vae,
                    num_samples=num_samples or spec.get("policy_samples") or cfg.num_action_samples,
                    state_key="psi" if extractor is None else "features",
                    feature_extractor=extractor)
    if predictor is not None:
        pol = TensorDictSequential(PredictiveRepresentation(predictor, frozen=True), pol)
    return pol.eval()
