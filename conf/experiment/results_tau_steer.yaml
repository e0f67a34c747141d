# @package _global_
# Variant of `results` (10k GVF + 10k BCQ updates): tau sets the steering only
# (`algo.gvf.tau_dims=[0]`): "keep steering as now, speed as the data's driver sets it". The
# discriminator reads the steering alone and rho = tau(steer) / mu(steer), so the held speeds
# of the random walk (88% of the rows, no mass under a Gaussian tau) no longer zero the ratio
# (docs/gvf.md, "How much of the data rho uses"). Compare with `results` and
# `results_correction_none` on the same dataset and seeds (docs/results.md).
defaults:
  - results
  - _self_
out: outputs/results_tau_steer
methods: [gvf_bcq]
gvf_overrides:
  - algo.gvf.tau_dims=[0]
