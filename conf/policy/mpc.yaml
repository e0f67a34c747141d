# MPC baseline (gvfrl.control.mpc) on the true pose plus an AMCL-like localization error.
# schema: MPCPolicyConfig
defaults:
  - mpc_schema
  - _self_
label: MPC
speed: null          # m/s reference; null = the run's max speed
calibrate_slip: true # the unicycle model is identified on the floor (gain x (1 - yaw slip))
options:             # keyword arguments of gvfrl.control.mpc.MPCController
  max_yaw_rate: 3.0  # rad/s, the simulated Jackal's yaw-rate limit (JackalParams.max_yaw_rate)
localization:        # "repeatable to within roughly 5 cm" (appendix); the split is a choice
  enabled: true
  bias_std: 0.04     # m, slowly varying bias (Gauss-Markov, stationary std)
  bias_tau_s: 5.0    # s, its correlation time
  jitter_std: 0.02   # m, white per-step jitter
  yaw_bias_std: 0.03 # rad
  yaw_jitter_std: 0.01
