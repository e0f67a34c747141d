# @package _global_
# Variant of `results_long` (GVF 50k + BCQ 50k, bf16, 1 h of data): tau sets the steering only
# (`algo.gvf.tau_dims=[0]`), the speed follows the behavior. At this scale the full tau leaves
# rho an effective sample of about 2% of the buffer, almost all of it from the held speeds
# (docs/gvf.md, "How much of the data rho uses"); this run asks what the steering-only ratio
# leaves and whether GVF-BCQ changes. Compare with `results_long` and
# `results_long_correction_none` on the same dataset and seed (docs/results.md).
defaults:
  - results_long
  - _self_
out: outputs/results_long_tau_steer
methods: [gvf_bcq]
gvf_overrides:
  - algo.gvf.tau_dims=[0]
