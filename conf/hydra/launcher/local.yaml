# Local multirun through joblib (hydra-joblib-launcher). One job at a time by default: the
# simulator and the updates use the CPU; raise n_jobs on a bigger machine.
defaults:
  - joblib
  - _self_
n_jobs: 1
