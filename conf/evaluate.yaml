# python -m gvfrl.evaluate [policy=pure_pursuit|mpc|checkpoint] [key=value ...]
# schema: gvfrl.evaluation.config.EvaluateConfig (see docs/evaluation.md)
# Closed-loop runs of one policy on every road x max speed x direction of `grid`, each
# `duration_s` seconds from the same start pose; outputs in the Hydra run folder (or out_dir).
defaults:
  - evaluate_schema
  - env: jackal
  - policy: pure_pursuit
  - _self_
  - override hydra/job_logging: stdout

grid:
  roads: [rectangle_round, oval, complex, rectangle_round-D, oval-D, complex-D]
  max_speeds: [0.4, 0.25]     # m/s; the speed command is clipped at this value
  directions: [ccw, cw]
duration_s: 300.0             # s per run (the paper: exactly 300 s)
seed: 0
workers: 2                    # spawned processes; 0/1 = serial
out_dir: null                 # null = the Hydra run folder
method: null                  # name in the tables; null = policy.label
plots: true
progress: true

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/evaluate/${now:%Y-%m-%d_%H-%M-%S}
