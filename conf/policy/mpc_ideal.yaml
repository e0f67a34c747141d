# The idealised MPC, reported beside the real-robot MPC (policy=mpc): its unicycle model is
# identified on the carpet at the reference speed (calibrate_slip), and the pose arrives at
# every control step without delay or map error (the Gauss-Markov bias and jitter remain).
# schema: MPCPolicyConfig
defaults:
  - mpc_schema
  - _self_
label: MPC-ideal
speed: null
calibrate_slip: true
options:
  horizon: 5
  min_spacing: 0.025
  downsample: 16
  max_yaw_rate: 3.0
localization:
  enabled: true
  update_interval_s: null   # a pose every control step
  latency_s: [0.0, 0.0]
  map_error_std: 0.0
  map_error_yaw_std: 0.0
  bias_std: 0.04
  bias_tau_s: 5.0
  jitter_std: 0.02
  yaw_bias_std: 0.03
  yaw_jitter_std: 0.01
