# python -m gvfrl.evaluate_predictions predictor=<run>/predictor.pt [key=value ...]
# schema: gvfrl.evaluation.prediction_config.EvaluatePredictionsConfig (docs/evaluation.md,
# "Are the predictions right?"). The learned GVFs phi against their Monte Carlo truth along
# laps of the training and test roads; outputs in the Hydra run folder (or out_dir).
defaults:
  - evaluate_predictions_schema
  - env: jackal
  - _self_
  - override hydra/job_logging: stdout

predictor: ???                # predictor.pt (train algo=gvf) or a GVF-BCQ policy.pt
states:
  roads: [circle, figure8, kidney, rectangle, serpent, triangle,
          rectangle_round, oval, complex, rectangle_round-D, oval-D, complex-D]
  directions: [ccw, cw]
  duration_s: 60.0            # s driven per lap by the random-walk controller
  warmup_s: 2.0               # s before the first kept state (start from rest)
  every_s: 1.0                # s between kept states
n_rollouts: 100               # tau rollouts per state
tau_std: [0.1, 0.1]           # rad, m/s: must be the trained algo.gvf.tau_std
tau_dims: [0, 1]              # must be the trained algo.gvf.tau_dims (the others are held)
scale_cumulant: true          # must be the trained algo.gvf.scale_cumulant
truncation_tol: 1e-3          # horizon K: gamma^K <= tol (K = 135 steps for gamma 0.95)
horizon: null
terminate_off_lane: false     # the offline learner never sees a termination
seed: 0
out_dir: null
plots: true
plot_laps: null              # [<road>_<dir>, ...]; null = the first lap of each group
progress: true
device: cpu
max_batch: 20000

hydra:
  run:
    dir: outputs/evaluate_predictions/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/evaluate_predictions/${now:%Y-%m-%d_%H-%M-%S}
