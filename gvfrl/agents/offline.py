"""Offline driving agents from a processed bag dataset: GVF-BCQ and E2E-BCQ.

GVF-BCQ (the paper's method): after the GVFs are trained (:class:`gvfrl.gvf.GVFTrainer`),
the frozen predictor computes psi = [phi, last steer, last target speed, speed] for every
dataset row (and its mirror image, the flip augmentation), and BCQ learns on psi with fully
connected networks. E2E-BCQ (the baseline): BCQ whose VAE, critics and actor share the
Fig. 10 image feature extractor and learn from pixels.

Reward of the transition (t -> t+1): ``r = v_{t+1} (cos beta_{t+1} - |alpha_{t+1}|)`` (m/s;
the Jackal reward, docs/method.md). The data never ends in a true terminal (a segment break
is not a terminal): BCQ bootstraps through every transition.

Both run on the shared run loop (:class:`gvfrl.training.RunLoop`): checkpoints (models,
optimizer, step, every RNG, the sampler's generator), exact resume with a config check, the
NaN stop (:class:`~gvfrl.training.NonFiniteLossError`), CSV logs every ``log_every`` updates.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from tqdm.auto import tqdm

from ..data.flip import flip_tensors_
from ..data.frames import ONE_FRAME, check_frame_lags
from ..data.transitions import DatasetTransitions
from ..objectives.precision import precision_dtype
from ..objectives.target_update import FusedSoftUpdate
from ..training import (RunLoop, compile_step, generator_state, make_adam, restore_generator, save_atomic,
                        seed_everything)
from ..modules.networks import (LIGHT_CHANNELS, LOWDIM_STATE_DIM, LOWDIM_STATE_KEY, PAPER_CHANNELS, ImageStateEncoder,
                                PredictiveRepresentation, make_lowdim_state)
from ..objectives.bcq import BCQLoss
from .bcq_networks import make_bcq_networks
from .bcq_policy import BCQPolicy

__all__ = ["BCQTrainConfig", "StateTable", "PsiTable", "LowDimTable", "ImageTransitions", "BCQTrainer", "jackal_reward",
           "make_e2e_extractor", "save_policy",
           "load_policy"]


@dataclass
class BCQTrainConfig:
    """BCQ hyperparameters. [paper] = appendix, [ref] = Fujimoto's code, [choice] = ours.

    total_updates: BCQ updates [paper: 5M for GVF-BCQ, 10M for E2E-BCQ]; batch_size [paper 128];
    lr [paper 1e-4]; gamma [choice 0.99, ref]; hidden [paper 256]; latent_dim [paper 4];
    kl_weight [paper 0.5]; num_action_samples (target and policy) [ref 10]; lmbda [ref 0.75];
    action_flexibility: perturbation range as a fraction of the action half range [ref 0.05,
    the reference's "phi"; d3rlpy's name]; target_update_rate: soft-update rate of the target
    networks [ref 0.005, the reference's "tau"]; action_low/high [paper: steer +-pi/2 rad,
    speed 0.1..0.6 m/s]; flip [paper]; augment: E2E-BCQ's image augmentations beyond the
    flip (``shift``, ``photometric``: :mod:`gvfrl.data.augment`, one draw shared by s and s')
    [choice: none]; light: E2E light extractor [choice]; normalize_actions:
    the VAE sees actions mapped to [-1, 1] (d3rlpy's convention) [choice: False, so that the
    paper's kl_weight 0.5 keeps its effect on the Jackal's raw units]; precision: "fp32"
    | "bf16" autocast of BCQLoss's no-grad target passes [speed]; frame_lags: the frames
    E2E-BCQ's image state stacks as channels (:mod:`gvfrl.data.frames`) [paper: ``[0]``; GVF-BCQ's
    predictor reads ``algo.gvf.frame_lags`` instead]; log_every, checkpoint_every (updates); seed.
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
    action_flexibility: float = 0.05
    target_update_rate: float = 0.005
    action_low: list = field(default_factory=lambda: [-math.pi / 2, 0.1])
    action_high: list = field(default_factory=lambda: [math.pi / 2, 0.6])
    flip: bool = True
    light: bool = False
    normalize_actions: bool = False
    augment: list = field(default_factory=list)
    precision: str = "fp32"
    frame_lags: list = field(default_factory=lambda: [0])
    log_every: int = 100
    checkpoint_every: int = 10_000
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("total_updates", "batch_size", "hidden", "latent_dim", "num_action_samples",
                     "log_every"):
            if getattr(self, name) < (0 if name == "total_updates" else 1):
                raise ValueError(f"BCQTrainConfig.{name} has an invalid value: {getattr(self, name)!r}")
        if not (self.lr > 0 and 0 <= self.gamma < 1 and 0 < self.target_update_rate <= 1):
            raise ValueError(f"BCQTrainConfig: lr {self.lr}, gamma {self.gamma}, target_update_rate "
                             f"{self.target_update_rate} out of range")
        if not self.action_flexibility >= 0:
            raise ValueError(f"BCQTrainConfig.action_flexibility must be >= 0, got {self.action_flexibility}")
        precision_dtype(self.precision, "BCQTrainConfig.precision")
        from ..data.augment import split_augmentations
        if split_augmentations(self.augment, "BCQTrainConfig.augment")[0]:
            raise ValueError("BCQTrainConfig.augment: the flip is BCQTrainConfig.flip; list only shift / photometric")
        check_frame_lags(self.frame_lags, "BCQTrainConfig.frame_lags")

    #: config keys of earlier versions and their names now.
    RENAMED = {"phi": "action_flexibility", "tau": "target_update_rate"}

    @classmethod
    def from_saved(cls, fields: dict) -> "BCQTrainConfig":
        """The config stored in a checkpoint or policy file, also one written before the renames."""
        fields = {cls.RENAMED.get(k, k): v for k, v in fields.items()}
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in fields.items() if k in known})


def jackal_reward(speed: torch.Tensor, alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """r = v (cos beta - |alpha|) (m/s)."""
    return speed * (torch.cos(beta) - alpha.abs())


def reward_of_next_row(data: DatasetTransitions) -> torch.Tensor:
    """The reward of transition t -> t + 1 for every row t (0 for the last row), (N,) m/s."""
    n = data.n_rows
    reward = torch.zeros(n)
    reward[:-1] = jackal_reward(data.column("speed")[1:], data.column("alpha")[1:], data.column("beta")[1:])
    return reward


class StateTable:
    """A fixed state vector per dataset row and per mirror image, and uniform transitions on it.

    ``representation`` (a TensorDict module) computes the state ``state_key`` of gathered rows
    (:meth:`DatasetTransitions.gather` keys, plus ``lowdim`` = [alpha_t, beta_t] of the row,
    negated on mirrored rows, when ``with_lowdim``), once, in chunks. Virtual index
    ``v = 2 t + f`` (f = 1: mirrored) of :class:`~gvfrl.data.transitions.DatasetTransitions`.
    ``sample(batch)`` draws transitions uniformly over the rows that start one. The table and
    its draws live on the representation's device (so BCQ's batches never cross the bus); the
    generator must be on that device. ``frame_lags``: the frames of the gathered images
    (:mod:`gvfrl.data.frames`), those the representation reads.
    """

    def __init__(self, dataset, representation, *, state_key: str, with_lowdim: bool = False,
                 flip: bool = True, chunk: int = 1024, generator: torch.Generator | None = None,
                 progress: bool = True, frame_lags=ONE_FRAME, lowdim_keys=("alpha", "beta")):
        self.data = DatasetTransitions(dataset, flip=flip, frame_lags=frame_lags)
        self.flip = flip
        self.state_key = state_key
        n = dataset.shape[0]
        param = next(representation.parameters(), None)
        self.device = param.device if param is not None else torch.device("cpu")
        representation.eval()
        lowdim = (torch.stack([self.data.column(k) for k in lowdim_keys], -1).float()
                  if with_lowdim else None)
        # a representation that reads no image (the oracle's) gets its rows from the columns:
        # no image is gathered or mirrored for it
        images = "pixels" in representation.in_keys
        states = []
        flips = (False, True) if flip else (False,)
        rows = torch.arange(n)
        with torch.no_grad():
            for f in flips:
                out = []
                it = range(0, n, chunk)
                for i in tqdm(it, desc=f"{state_key} ({'mirrored' if f else 'original'})",
                              disable=not progress, leave=False):
                    r = rows[i:i + chunk]
                    if images:
                        td = self.data.gather(DatasetTransitions.virtual_index(r, f), with_next=False)
                    else:
                        low = {"speed": self.data.column("speed")[r].float().unsqueeze(-1),
                               "last_action": self.data.column("last_action")[r].float()}
                        td = TensorDict(flip_tensors_(low) if f else low, [len(r)])  # a dict: new tensors
                    if lowdim is not None:  # the flip negates alpha, beta, beta_ahead (gvfrl.data.flip)
                        td.set("lowdim", -lowdim[r] if f else lowdim[r])
                    out.append(representation(td.to(self.device)).get(state_key))
                states.append(torch.cat(out))
        # state[v] for v = 2 t + f
        self.states = torch.stack(states, 1).reshape(n * len(flips), -1) if flip else states[0]
        self.state_dim = self.states.shape[-1]
        self.action = self.data.column("action").to(self.device, copy=True)
        self.reward_next = reward_of_next_row(self.data).to(self.device)
        self.starts = self.data.transition_rows().to(self.device)
        self.generator = generator or torch.Generator(device=self.device).manual_seed(0)

    def _state(self, rows, f):
        return self.states[rows * 2 + f] if self.flip else self.states[rows]

    def sample(self, batch_size: int) -> TensorDict:
        dev = self.device
        rows = self.starts[torch.randint(len(self.starts), (batch_size,), generator=self.generator, device=dev)]
        f = (torch.randint(2, (batch_size,), generator=self.generator, device=dev) if self.flip
             else torch.zeros(batch_size, dtype=torch.long, device=dev))
        action = self.action[rows].clone()
        action[:, 0] = torch.where(f.bool(), -action[:, 0], action[:, 0])
        zeros = torch.zeros(batch_size, 1, dtype=torch.bool, device=dev)
        key = self.state_key
        return TensorDict({
            key: self._state(rows, f), "action": action,
            "next": {key: self._state(rows + 1, f), "reward": self.reward_next[rows].unsqueeze(-1),
                     "done": zeros, "terminated": zeros},
        }, [batch_size])


class PsiTable(StateTable):
    """psi of every dataset row and of its mirror image, computed once by a frozen predictor
    (GVF-BCQ's BCQ data; :class:`StateTable`, state key ``psi``), from the frames the predictor
    was trained on (``frame_lags``)."""

    def __init__(self, dataset, predictor: TensorDictModule, *, flip: bool = True,
                 chunk: int = 1024, generator: torch.Generator | None = None,
                 progress: bool = True, frame_lags=ONE_FRAME):
        super().__init__(dataset, PredictiveRepresentation(predictor, frozen=True), state_key="psi",
                         flip=flip, chunk=chunk, generator=generator, progress=progress, frame_lags=frame_lags)

    @property
    def psi(self) -> torch.Tensor:
        """psi[v] of every virtual index v."""
        return self.states


class LowDimTable(StateTable):
    """The oracle's state [alpha_t, beta_t, last steer, last speed, speed] of every dataset row
    and of its mirror image, from the dataset's labels (``algo=lowdim_bcq``; state key
    ``lowdim_state``, :func:`gvfrl.modules.networks.make_lowdim_state`); ``lowdim_keys`` the two
    label fields (``[alpha, beta_ahead]``: the road angle ahead instead of beta)."""

    def __init__(self, dataset, *, flip: bool = True, chunk: int = 4096,
                 generator: torch.Generator | None = None, progress: bool = True,
                 lowdim_keys=("alpha", "beta")):
        from ..data.flip import NEGATED_KEYS
        keys = [str(k) for k in lowdim_keys]
        if len(keys) != 2 or any(k not in NEGATED_KEYS or k not in dataset.keys() for k in keys):
            raise ValueError(f"algo.lowdim_keys = {keys}: need two label fields of the dataset that the "
                             f"mirror negates (alpha, beta, beta_ahead); the dataset has {sorted(dataset.keys())}")
        super().__init__(dataset, make_lowdim_state(), state_key=LOWDIM_STATE_KEY, with_lowdim=True,
                         flip=flip, chunk=chunk, generator=generator, progress=progress, lowdim_keys=keys)


class ImageTransitions:
    """Uniform transitions with images for E2E-BCQ, gathered from the memory-mapped dataset
    (``frame_lags`` stacked as channels)."""

    def __init__(self, dataset, *, flip: bool = True, generator: torch.Generator | None = None,
                 frame_lags=ONE_FRAME):
        self.data = DatasetTransitions(dataset, flip=flip, frame_lags=frame_lags)
        self.flip = flip
        self.starts = self.data.transition_rows()
        self.reward_next = reward_of_next_row(self.data)
        self.generator = generator or torch.Generator().manual_seed(0)

    def sample(self, batch_size: int) -> TensorDict:
        rows = self.starts[torch.randint(len(self.starts), (batch_size,), generator=self.generator)]
        f = (torch.randint(2, (batch_size,), generator=self.generator) if self.flip
             else torch.zeros(batch_size, dtype=torch.long))
        td = self.data.gather(DatasetTransitions.virtual_index(rows, f), with_next=True)
        td.set(("next", "reward"), self.reward_next[rows].unsqueeze(-1))
        del td["next", "cumulant"]
        return td


def make_e2e_extractor(h: int = 60, w: int = 120, light: bool = False, in_channels: int = 1) -> TensorDictModule:
    """The Fig. 10 extractor shared by E2E-BCQ's networks: writes ``features`` (images of
    ``in_channels`` stacked frames)."""
    enc = ImageStateEncoder(h, w, channels=LIGHT_CHANNELS if light else PAPER_CHANNELS, in_channels=in_channels)
    return TensorDictModule(enc, in_keys=["pixels", "speed", "last_action"], out_keys=["features"])


class BCQTrainer(RunLoop):
    """Trains a :class:`~gvfrl.objectives.BCQLoss` on batches from ``sampler``, on the run loop.

    Args:
        config: BCQTrainConfig; sampler: object with ``sample(batch_size) -> TensorDict`` and
        a ``generator`` attribute (checkpointed); state_dim: length of the state vector;
        feature_extractor: E2E-BCQ's shared extractor (None for GVF-BCQ, state key ``psi``);
        state_key: the state's key in the sampler's batches (None: ``psi``, or ``features``
        with an extractor; the oracle's ``lowdim_state``);
        out_dir: checkpoints (``checkpoint.pt``) and CSV logs (``<out_dir>/bcq/scalars``);
        device, compile, cudagraphs: as :class:`gvfrl.gvf.GVFTrainer`.
    """

    exp_name = "bcq"

    def __init__(self, config: BCQTrainConfig, sampler, state_dim: int, *,
                 feature_extractor: TensorDictModule | None = None, out_dir=None, device="cpu",
                 compile: bool = False, cudagraphs: bool = False, state_key: str | None = None):
        self._init_loop(config=config, out_dir=out_dir, total=config.total_updates, log_every=config.log_every,
                        checkpoint_every=config.checkpoint_every, device=device)
        self.sampler = sampler
        seed_everything(config.seed)
        low = torch.tensor(config.action_low, dtype=torch.float32)
        high = torch.tensor(config.action_high, dtype=torch.float32)
        self.nets = make_bcq_networks(state_dim, low, high, hidden=config.hidden,
                                      latent_dim=config.latent_dim,
                                      action_flexibility=config.action_flexibility,
                                      normalize_actions=config.normalize_actions, device=self.device)
        self.feature_extractor = None if feature_extractor is None else feature_extractor.to(self.device)
        self.state_key = state_key or ("psi" if feature_extractor is None else "features")
        self.loss = BCQLoss(self.nets.actor, self.nets.qvalue, self.nets.vae,
                            bounds=(low.to(self.device), high.to(self.device)),
                            feature_extractor=self.feature_extractor,
                            num_action_samples=config.num_action_samples, lmbda=config.lmbda,
                            kl_weight=config.kl_weight, autocast_dtype=precision_dtype(config.precision))
        self.loss.set_keys(state=self.state_key)
        self.loss.make_value_estimator(gamma=config.gamma)
        self.updater = FusedSoftUpdate(self.loss, tau=config.target_update_rate)
        self.optim = make_adam(self.loss.parameters(), config.lr, fused=True, capturable=cudagraphs)
        self.augmentations = tuple(config.augment)
        if self.augmentations and feature_extractor is None:
            raise ValueError(f"BCQTrainConfig.augment={list(config.augment)}: augmentations act on images, "
                             "E2E-BCQ's state; GVF-BCQ learns on psi (augment the GVF stage: algo.gvf.augment)")
        self.augment_generator = torch.Generator(device=self.device).manual_seed(config.seed + 7919)
        self.compiled = bool(compile or cudagraphs)
        if self.compiled:  # build the loss's cached target/detached copies eagerly, outside the graph
            for name in ("_cached_target_actor", "_cached_target_qvalue", "_cached_detached_qvalue"):
                getattr(self.loss, name, None)
        self._learn = compile_step(self._eager_learn if not self.compiled else self._graph_learn,
                                   compile=compile, cudagraphs=cudagraphs, device=self.device, where="BCQTrainer")

    LOSSES = ("loss_vae", "loss_qvalue", "loss_actor")

    def _graph_learn(self, batch):
        return self._learn_step(batch, None)

    def _eager_learn(self, batch):
        return self._learn_step(batch, self.check_finite)

    def _learn_step(self, batch, check):
        out = self.loss(batch)
        if check is not None:
            for k in self.LOSSES:
                check(k, out[k])
        total = out["loss_vae"] + out["loss_qvalue"] + out["loss_actor"]
        self.optim.zero_grad(set_to_none=True)
        total.backward()
        self.optim.step()
        self.updater.step()
        return {k: out[k].detach() for k in (*self.LOSSES, "pred_value")}

    def update(self) -> dict[str, torch.Tensor]:
        batch = self.sampler.sample(self.config.batch_size)
        if self.device.type != "cpu":
            batch = batch.to(self.device, non_blocking=True)
        if self.augmentations:
            from ..data.augment import augment_batch
            batch = augment_batch(batch, self.augmentations, self.augment_generator)
        metrics = self._learn(batch)
        if self.compiled:
            for k in self.LOSSES:
                self.check_finite(k, metrics[k])
        return metrics

    def on_train_end(self, records):
        if self.out_dir is not None:
            self.save_checkpoint()
        return records

    def learner_state(self) -> dict:
        return {"loss": self.loss.state_dict(), "optim": self.optim.state_dict(),
                "sampler_rng": generator_state(self.sampler.generator),
                "augment_rng": generator_state(self.augment_generator)}

    def load_learner_state(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        restore_generator(self.sampler.generator, state["sampler_rng"], "BCQTrainer sampler generator")
        if "augment_rng" in state:
            restore_generator(self.augment_generator, state["augment_rng"], "BCQTrainer augment generator")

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
    """Write a deployable policy: ``kind`` "gvf_bcq" (predictor + BCQ on psi), "e2e_bcq" or
    "lowdim_bcq" (BCQ on the true [alpha, beta, last action, speed]: the oracle)."""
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
    ``pixels``, ``speed``, ``last_action`` (the oracle: ``lowdim``, ``speed``, ``last_action``)
    and writing ``action`` ([steer rad, speed m/s])."""
    from ..modules.networks import make_gvf_predictor
    st = torch.load(path, map_location="cpu", weights_only=False)
    cfg = BCQTrainConfig.from_saved(st["bcq_config"])
    spec = st["spec"]
    low = torch.tensor(cfg.action_low, dtype=torch.float32)
    high = torch.tensor(cfg.action_high, dtype=torch.float32)
    h, w = spec.get("image_hw", (60, 120))
    frame_lags = ONE_FRAME
    if st["kind"] == "gvf_bcq":
        frame_lags = check_frame_lags(spec.get("frame_lags", ONE_FRAME), f"{path}: spec.frame_lags")
        predictor = make_gvf_predictor(h, w, spec["n_phi"], light=spec.get("light", False),
                                       in_channels=len(frame_lags))
        predictor.load_state_dict(st["predictor"])
        state_dim, extractor = spec["n_phi"] + 3, None
    elif st["kind"] == "lowdim_bcq":
        state_dim, predictor, extractor = LOWDIM_STATE_DIM, None, None
    elif st["kind"] == "e2e_bcq":
        frame_lags = check_frame_lags(cfg.frame_lags, f"{path}: bcq_config.frame_lags")
        extractor = make_e2e_extractor(h, w, light=cfg.light, in_channels=len(frame_lags))
        extractor.load_state_dict(st["extractor"])
        state_dim, predictor = extractor.module.out_features, None
    else:
        raise ValueError(f"{path}: unknown policy kind {st['kind']!r}")
    nets = make_bcq_networks(state_dim, low, high, hidden=cfg.hidden, latent_dim=cfg.latent_dim,
                             action_flexibility=cfg.action_flexibility,
                             normalize_actions=cfg.normalize_actions)
    nets.actor.load_state_dict(st["actor"])
    nets.qvalue.load_state_dict(st["qvalue"])
    nets.vae.load_state_dict(st["vae"])
    lowdim = st["kind"] == "lowdim_bcq"
    pol = BCQPolicy(nets.actor, nets.qvalue, nets.vae,
                    num_samples=num_samples or spec.get("policy_samples") or cfg.num_action_samples,
                    state_key=LOWDIM_STATE_KEY if lowdim else ("psi" if extractor is None else "features"),
                    feature_extractor=extractor)
    if predictor is not None:
        pol = TensorDictSequential(PredictiveRepresentation(predictor, frozen=True), pol)
    elif lowdim:  # reads ``lowdim`` = [alpha, beta] (the evaluator supplies it: truth or localization)
        pol = TensorDictSequential(make_lowdim_state(), pol)
        pol.lowdim_keys = tuple(spec.get("lowdim_keys", ("alpha", "beta")))
        pol.beta_ahead_m = float(spec.get("beta_ahead_m", 0.0))  # the distance of its beta_ahead (m)
    pol.frame_lags = frame_lags  # the frames its ``pixels`` stack (closed loop: a FrameStack)
    return pol.eval()
