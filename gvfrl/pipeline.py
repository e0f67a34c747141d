"""``python -m gvfrl.pipeline``: the whole Jackal pipeline of the paper, end to end (``make demo``).

Stages (each resumes or is skipped when its output is complete, so an interrupted run is
simply started again):

1. preview: a pure-pursuit lap in each simulated world (camera strip, trajectory, metrics);
2. collect: random-walk bags on training roads (``python -m gvfrl.collect``);
3. process: bags -> the 10 Hz dataset (``python -m gvfrl.process``);
4. train: GVF predictions, then BCQ on psi (``python -m gvfrl.train algo=gvf_bcq``);
5. evaluate: GVF-BCQ, MPC and pure pursuit in closed loop on a test road
   (``python -m gvfrl.evaluate``), one combined table (``results.md``) and the figures.

The default is the demo scale (minutes on a 2-core CPU); ``+experiment=paper`` sets the
paper's (40 h of data, 500k buffer, 5M + 5M updates) for users with the hardware.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import hydra
from hydra import compose
from omegaconf import DictConfig, OmegaConf

from .bags.config import ControllerConfig
from .config import CameraSchema

__all__ = ["PipelineConfig", "run_pipeline"]


@dataclass
class PipelineConfig:
    """``conf/pipeline.yaml``. Lengths m, speeds m/s, durations s."""

    out: str = "outputs/demo"
    seed: int = 0                 # data collection, and the training seed when train_seeds is empty
    # training seeds on the one dataset (GVF-BCQ, E2E-BCQ; each evaluated with its own seed);
    # empty = [seed] in the flat layout (train/, eval/<method>); a list, even of one seed, uses
    # seed<k> folders. With several, results.md adds means with 95% CIs over seeds (seeds.md).
    train_seeds: List[int] = field(default_factory=list)
    preview: bool = True
    # collect
    train_roads: List[str] = field(default_factory=lambda: ["circle", "kidney", "serpent"])
    directions: List[str] = field(default_factory=lambda: ["ccw", "cw"])
    seconds_per_bag: float = 45.0
    # the simulated camera of the bags, of the evaluations and of the prediction check (one
    # value for all three: a policy is evaluated through the camera its data was recorded with)
    camera: CameraSchema = field(default_factory=CameraSchema)
    # the random-walk controller of the bags and of the prediction check's laps (one value for
    # both: the check's states resemble the training data's)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    # process: > 0 also writes the label beta_ahead, the road angle this far ahead (m; not the
    # appendix's; docs/bags.md "Extra labels"), for algo.gvf.cumulants=[alpha,beta_ahead]
    beta_ahead_m: float = 0.0
    # train (overrides of conf/train.yaml, e.g. "algo.gvf.total_updates=4000")
    train_overrides: List[str] = field(default_factory=list)
    e2e_overrides: List[str] = field(default_factory=list)  # for algo=e2e_bcq
    # appended to train_overrides for GVF-BCQ (and its prediction check): an ablation of an
    # experiment without copying its list, e.g. gvf_overrides=[algo.gvf.correction=none]
    gvf_overrides: List[str] = field(default_factory=list)
    # evaluate
    eval_roads: List[str] = field(default_factory=lambda: ["rectangle_round"])
    eval_speeds: List[float] = field(default_factory=lambda: [0.4])
    eval_directions: List[str] = field(default_factory=lambda: ["ccw", "cw"])
    eval_seconds: float = 90.0
    methods: List[str] = field(default_factory=lambda: ["gvf_bcq", "mpc", "pure_pursuit"])
    # the prediction check of every trained GVF-BCQ predictor (python -m gvfrl.evaluate_predictions)
    # into <out>/predictions[/seed<k>]; about a minute each
    check_predictions: bool = False
    workers: int = 2
    progress: bool = True
    # gvfrl.malloc, applied when the first train stage starts and kept by this process for
    # the stages after it; on in +experiment=paper
    keep_freed_memory: bool = False
    # where training and the learned policies' evaluation run: auto | cpu | cuda | cuda:N
    device: str = "auto"
    # only write the report of the evaluations already done (nothing is collected, trained or
    # evaluated); results.md lists what has not run yet
    report_only: bool = False
    # what is known about this configuration's results (measured elsewhere, with its source),
    # printed after the run and put at the top of results.md; "" = nothing
    notice: str = ""


def _register():
    from hydra.core.config_store import ConfigStore
    from .train import register_configs as reg_train
    from .bags.config import register_configs as reg_bags
    from .evaluation.config import register_eval_configs
    from .evaluation.prediction_config import register_prediction_configs
    reg_train()
    reg_bags()
    register_eval_configs()
    register_prediction_configs()
    ConfigStore.instance().store(name="pipeline_schema", node=PipelineConfig)


def _compose(name: str, values: dict, *, choices=(), overrides=()) -> DictConfig:
    """``conf/<name>.yaml`` with the config-group ``choices`` (e.g. "algo=gvf_bcq") and the
    user's ``overrides`` strings, then the pipeline's typed ``values`` set key by key (the
    structured schema checks each type): no value is turned back into an override string."""
    c = compose(name, overrides=[*choices, *overrides])
    for key, value in values.items():
        OmegaConf.update(c, key, value.as_posix() if isinstance(value, Path) else value, merge=False)
    return c


def _section(cfg, name: str, prefix: str) -> dict:
    """The pipeline's section ``name`` as ``{"<prefix>.<field>": value}`` (set into a stage's
    config key by key, so that its schema checks each value)."""
    sec = getattr(cfg, name)
    sec = OmegaConf.to_container(sec) if OmegaConf.is_config(sec) else dict(vars(sec))
    return {f"{prefix}.{k}": v for k, v in sec.items()}



def _stage(name: str) -> None:
    print(f"\n=== gvfrl.pipeline: {name} ===", flush=True)


def _collect(cfg, out: Path) -> Path:
    from .bags.collect import collect
    bags = out / "bags"
    if (bags / "DONE").exists():
        print(f"bags already collected in {bags}")
        return bags
    if bags.exists():  # an interrupted collection: its last bag may be partial
        shutil.rmtree(bags)
    c = _compose("collect", {"out": bags, "roads": list(cfg.train_roads), "directions": list(cfg.directions),
                             "seconds_per_bag": cfg.seconds_per_bag, "seed": cfg.seed, "progress": cfg.progress,
                             "workers": cfg.workers,
                             **_section(cfg, "camera", "camera"), **_section(cfg, "controller", "controller")})
    collect(OmegaConf.to_object(c))
    (bags / "DONE").write_text("complete\n")
    return bags


def _process(cfg, out: Path, bags: Path) -> Path:
    from .bags.build import build_dataset
    ds = out / "dataset"
    if (ds / "meta.json").exists():
        from .data.dataset import labelled_beta_ahead_m
        have = labelled_beta_ahead_m(ds)
        if cfg.beta_ahead_m > 0 and have != cfg.beta_ahead_m:
            raise ValueError(f"pipeline.beta_ahead_m: the dataset {ds} was built with beta_ahead_m = {have}, "
                             f"not {cfg.beta_ahead_m}; add the label without decoding an image: "
                             f"`python -m gvfrl.process out={ds} relabel=true beta_ahead_m={cfg.beta_ahead_m}`")
        print(f"dataset already built in {ds}")
        return ds
    c = _compose("process", {"inputs": [bags.as_posix()], "out": ds, "roads_file": bags / "roads.yaml",
                             "workers": cfg.workers, "progress": cfg.progress,
                             "beta_ahead_m": cfg.beta_ahead_m})
    build_dataset(OmegaConf.to_object(c))
    return ds


def train_seeds(cfg) -> list[int]:
    """The training seeds: ``cfg.train_seeds``, or ``[cfg.seed]`` when it is empty."""
    seeds = [int(s) for s in (cfg.train_seeds or [cfg.seed])]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"pipeline.train_seeds: {seeds} repeats a seed")
    return seeds


def _seed_dir(cfg, folder: Path, seed: int) -> Path:
    """``train/`` when ``train_seeds`` is empty (one run, ``cfg.seed``); ``train/seed<k>`` for every
    seed a ``train_seeds`` list names, even one, so a study can add seeds later
    (``train_seeds=[0]``, then ``[0,1,2]``) without moving or retraining the first."""
    return folder / f"seed{seed}" if cfg.train_seeds else folder


def gvf_bcq_overrides(cfg) -> list[str]:
    """The train overrides of GVF-BCQ: ``train_overrides``, then ``gvf_overrides``."""
    return [*cfg.train_overrides, *cfg.gvf_overrides]


#: per learned method: its training folder under ``<out>`` and its stage title
TRAIN_DIRS = {"gvf_bcq": "train", "e2e_bcq": "train_e2e", "lowdim_bcq": "train_lowdim"}
_TRAIN_TITLES = {"gvf_bcq": "GVF predictions, then BCQ on psi", "e2e_bcq": "E2E-BCQ on pixels",
                 "lowdim_bcq": "the oracle, BCQ on the true alpha and beta"}


def train_overrides_of(cfg, algo: str) -> list[str]:
    """A learned method's train overrides: GVF-BCQ ``train_overrides`` + ``gvf_overrides``,
    E2E-BCQ ``e2e_overrides``, the oracle ``train_overrides`` (its BCQ stage is GVF-BCQ's)."""
    if algo == "gvf_bcq":
        return gvf_bcq_overrides(cfg)
    return list(cfg.e2e_overrides) if algo == "e2e_bcq" else list(cfg.train_overrides)


def _train(cfg, out: Path, ds: Path, algo: str, seed: int) -> Path:
    """Train ``algo`` (gvf_bcq, e2e_bcq or lowdim_bcq) with ``seed`` into ``<out>/<TRAIN_DIRS[algo]>``
    (``.../seed<k>`` with several seeds); a finished policy is kept, an interrupted run resumes."""
    from .train import run as train_run
    tdir = _seed_dir(cfg, out / TRAIN_DIRS[algo], seed)
    overrides = train_overrides_of(cfg, algo)
    c = _compose("train", {"dataset": ds, "out_dir": tdir, "seed": seed, "progress": cfg.progress,
                           "keep_freed_memory": cfg.keep_freed_memory, "device": cfg.device},
                 choices=[f"algo={algo}"], overrides=overrides)
    if not (tdir / "policy.pt").exists():
        train_run(c)
    else:
        print(f"policy already trained: {tdir / 'policy.pt'}")
    return tdir / "policy.pt"


def _check_predictions(cfg, out: Path, policy: Path, seed: int) -> Path:
    """The GVF predictions of ``policy`` against the simulator's truth into
    ``<out>/predictions`` (``.../seed<k>``); kept once done. tau and the cumulant scaling are
    the trained ones (``algo.gvf`` of the train config)."""
    from .evaluation.predictions import evaluate_predictions
    pdir = _seed_dir(cfg, out / "predictions", seed)
    if (pdir / "metrics.json").exists():
        print(f"predictions already checked: {pdir}")
        return pdir
    gvf = _compose("train", {}, choices=["algo=gvf_bcq"], overrides=gvf_bcq_overrides(cfg)).algo.gvf
    c = _compose("evaluate_predictions", {"predictor": policy, "out_dir": pdir, "progress": cfg.progress,
                                          "device": cfg.device, "tau_std": list(gvf.tau_std),
                                          "tau_dims": list(gvf.tau_dims),
                                          "scale_cumulant": bool(gvf.scale_cumulant), "seed": seed,
                                          **_section(cfg, "camera", "env.camera"),
                                          **_section(cfg, "controller", "states.behavior")})
    evaluate_predictions(c, pdir)
    return pdir


_POLICY = {"gvf_bcq": ("checkpoint", "GVF-BCQ"), "e2e_bcq": ("checkpoint", "E2E-BCQ"),
           "lowdim_bcq": ("checkpoint", "LowDim-BCQ"),
           "mpc": ("mpc", "MPC"), "mpc_ideal": ("mpc_ideal", "MPC-ideal"), "pure_pursuit": ("pure_pursuit", "PP")}
LEARNED = ("gvf_bcq", "e2e_bcq", "lowdim_bcq")


def _evaluations(cfg, out: Path) -> list[tuple[str, int | None, Path]]:
    """(method, training seed or None, evaluation folder) of every evaluation the config asks
    for: a learned method once per training seed, a controller once."""
    jobs = []
    for method in cfg.methods:
        if method not in _POLICY:
            raise ValueError(f"pipeline.methods: unknown method {method!r} (known: {list(_POLICY)})")
        for seed in (train_seeds(cfg) if method in LEARNED else [None]):
            edir = out / "eval" / method
            jobs.append((method, seed, edir if seed is None else _seed_dir(cfg, edir, seed)))
    return jobs


def _read_rows(edir: Path, seed: int | None) -> list[dict]:
    from .evaluation.outputs import read_summary_csv
    return [{**r, "train_seed": seed} for r in read_summary_csv(edir / "summary.csv")]


def _evaluate(cfg, out: Path, policies: dict) -> list[dict]:
    """Evaluate every method; a learned one once per training seed (with that seed), a
    controller once (with ``cfg.seed``). Each row carries its ``train_seed`` (None for the
    controllers)."""
    from .evaluation import evaluate
    rows = []
    for method, seed, edir in _evaluations(cfg, out):
        group, label = _POLICY[method]
        if not (edir / "summary.csv").exists():
            values = {"policy.label": label, "out_dir": edir, "grid.roads": list(cfg.eval_roads),
                      "grid.max_speeds": [float(v) for v in cfg.eval_speeds],
                      "grid.directions": list(cfg.eval_directions), "duration_s": cfg.eval_seconds,
                      "seed": cfg.seed if seed is None else seed, "workers": cfg.workers,
                      "progress": cfg.progress, **_section(cfg, "camera", "env.camera")}
            if group == "checkpoint":
                values.update({"policy.path": policies[method, seed], "policy.device": cfg.device})
            evaluate(_compose("evaluate", values, choices=[f"policy={group}"]), edir)
        rows += _read_rows(edir, seed)
    return rows


def report_existing(cfg) -> Path:
    """``report_only=true``: the report of the evaluations already on disk, without collecting,
    training or evaluating anything; results.md lists the ones not run yet."""
    out = Path(cfg.out)
    rows, missing = [], []
    for method, seed, edir in _evaluations(cfg, out):
        if (edir / "summary.csv").exists():
            rows += _read_rows(edir, seed)
        else:
            missing.append(f"{method}" + ("" if seed is None else f" (training seed {seed})"))
    if not rows:
        raise SystemExit(f"gvfrl.pipeline: report_only: no evaluation under {out / 'eval'} yet")
    results = _combine(out, rows)
    if missing:
        results.write_text(results.read_text() + "\n## Not run yet\n\n" +
                           "".join(f"- {m}\n" for m in missing))
    print(results.read_text())
    return results


def _combine(out: Path, rows: list[dict]) -> Path:
    from .evaluation.plots import plot_evaluation
    from .evaluation.outputs import read_trace_csv
    from .evaluation.report import write_report
    comb = out / "eval" / "combined"
    comb.mkdir(parents=True, exist_ok=True)
    traces = {}
    seeds = {r["train_seed"] for r in rows if r["train_seed"] is not None}
    first = min(seeds, default=None)
    for method_dir in (out / "eval").iterdir():
        if method_dir.name == "combined":
            continue
        for runs in (method_dir / "runs", method_dir / f"seed{first}" / "runs"):
            for f in sorted(runs.glob("*.csv")):
                traces[f.stem] = read_trace_csv(f)
    if len(seeds) > 1:
        from .evaluation.seed_report import write_seed_report
        text = write_seed_report(comb / "seeds.md", rows,
                                 title=f"gvfrl pipeline ({out.name}): {len(seeds)} training seeds").read_text()
        rows_first = [r for r in rows if r["train_seed"] in (None, first)]
        report = write_report(comb, rows_first, title=f"gvfrl pipeline ({out.name}): closed-loop evaluation, "
                                                      f"training seed {first} (all seeds: seeds.md)")
        (out / "results.md").write_text(text + "\n\n" + report.read_text())
        from .evaluation.seed_curves import plot_seed_curves
        plot_seed_curves(out, comb)
    else:
        report = write_report(comb, rows, title=f"gvfrl pipeline ({out.name}): closed-loop evaluation")
        shutil.copy(report, out / "results.md")
    plot_evaluation(None, [r for r in rows if r["train_seed"] in (None, first)],
                    out_dir=comb, traces=traces, trajectories=False)
    return out / "results.md"


def run_pipeline(cfg) -> Path:
    if cfg.report_only:
        return report_existing(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    times = {}
    if cfg.preview:
        _stage("preview: a pure-pursuit lap in each world")
        from .preview import preview_lap
        for world, road in (("jackal", cfg.eval_roads[0]), ("torcs", "dirt-4")):
            m = preview_lap(world, road, out / "preview")
            print(f"{world}/{road}: reward/s {m['reward_per_s']:.3f}, mean |alpha| "
                  f"{m['avg_abs_alpha']:.3f}, {m['steps']} steps")
        times["preview"] = time.time() - t0
    t = time.time()
    _stage("collect: random-walk bags")
    bags = _collect(cfg, out)
    times["collect"] = time.time() - t
    t = time.time()
    _stage("process: bags -> dataset")
    ds = _process(cfg, out, bags)
    times["process"] = time.time() - t
    t = time.time()
    policies = {}
    for seed in train_seeds(cfg):
        for algo in [m for m in cfg.methods if m in LEARNED]:
            _stage(f"train: {_TRAIN_TITLES[algo]} (seed {seed})")
            policies[algo, seed] = _train(cfg, out, ds, algo, seed)
    times["train"] = time.time() - t
    if cfg.check_predictions and "gvf_bcq" in cfg.methods:
        t = time.time()
        _stage("check: the GVF predictions against the simulator's truth")
        for seed in train_seeds(cfg):
            _check_predictions(cfg, out, policies["gvf_bcq", seed], seed)
        times["check_predictions"] = time.time() - t
    t = time.time()
    _stage("evaluate: " + ", ".join(cfg.methods))
    rows = _evaluate(cfg, out, policies)
    results = _combine(out, rows)
    times["evaluate"] = time.time() - t
    times["total"] = time.time() - t0
    (out / "pipeline_times.json").write_text(json.dumps(times, indent=2))
    if cfg.notice:
        results.write_text(f"> **Note.** {cfg.notice.strip()}\n\n" + results.read_text())
    print("\n" + results.read_text())
    if cfg.notice:
        print(f"NOTE: {cfg.notice.strip()}\n")
    print(f"gvfrl.pipeline: done in {times['total'] / 60:.1f} min; results in {results}; "
          f"figures under {out}")
    return results


_register()


@hydra.main(version_base="1.3", config_path="../conf", config_name="pipeline")
def main(cfg: DictConfig) -> None:
    run_pipeline(cfg)


if __name__ == "__main__":
    main()
