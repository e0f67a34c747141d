# python -m gvfrl.readability dataset=<train dataset> eval_datasets=[<dataset>, ...] [key=value ...]
# schema: gvfrl.evaluation.readability_config.ReadabilityConfig (docs/evaluation.md, "Can the
# predictions be read?"). Supervised regressors of the GVF targets from the predictor's inputs.
defaults:
  - readability_schema
  - _self_
  - override hydra/job_logging: stdout

world: jackal                 # jackal: rows of processed datasets; torcs: rollouts (--config-name readability_torcs)
dataset: null                 # processed dataset of the training roads (the end of each bag held out); required for jackal
eval_datasets: []             # processed datasets of other roads (validation, test): every row scored
gammas: [0.0, 0.5, 0.9, 0.95] # the GVF's continuations (targets: the data's discounted returns)
scale_cumulant: true          # (1 - gamma) scaling, as algo.gvf.scale_cumulant
truncation_tol: 1e-3
holdout_fraction: 0.15        # the last 15% of each training bag is held out
gap_steps: 20                 # 2 s left out before it
fractions: [0.125, 0.25, 0.5, 1.0]   # the data-size curve (first share of each bag)
light: true                   # the extractor of the results' GVF (false: paper-sized)
frame_lags: [0]                # frames stacked as input channels, lags in rows ([0, 10]: + the frame 1 s earlier)
steps: 3000                   # Adam updates per model (the same for every fraction)
batch_size: 64
lr: 3e-4
flip: true                    # the paper's flip augmentation
gvf_predictor: null           # a predictor.pt / GVF-BCQ policy.pt scored on the same rows
seed: 0
threads: 0
out_dir: null
plots: true
progress: true

hydra:
  run:
    dir: outputs/readability/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/readability/${now:%Y-%m-%d_%H-%M-%S}
