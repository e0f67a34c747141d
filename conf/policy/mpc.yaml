# MPC baseline (gvfrl.control.mpc) as the appendix describes the real robot's: LIDAR
# scan-matching localization (irregular scans below 10 Hz, a repeatable map error, latency)
# and the nominal unicycle model, not calibrated for the carpet's slip. The idealised MPC
# (calibrated model, synchronous instant localization) is policy=mpc_ideal.
# schema: MPCPolicyConfig
defaults:
  - mpc_schema
  - _self_
label: MPC
speed: null            # m/s reference; null = the run's max speed
calibrate_slip: false  # "inaccurate modeling of the steering characteristics on carpet floors"
options:               # keyword arguments of gvfrl.control.mpc.MPCController
  horizon: 5           # "The MPC had an optimization window of 5 steps into the future"
  min_spacing: 0.025   # "the minimum distance between two consecutive waypoints was 2.5cm"
  downsample: 16       # "the waypoints were then downsampled by a factor of 16"
  max_yaw_rate: 3.0    # rad/s, the simulated Jackal's yaw-rate limit (JackalParams.max_yaw_rate)
localization:          # see gvfrl.evaluation.config.LocalizationNoiseConfig (choices marked)
  enabled: true
  update_interval_s: [0.12, 0.3]  # "the localization messages were output at less than 10Hz"
  latency_s: [0.1, 0.3]           # scan -> pose delivered to the controller (choice)
  map_error_std: 0.03             # m, repeatable error of the map (choice)
  map_error_yaw_std: 0.02         # rad (choice)
  map_error_length_m: 0.6         # m, its correlation length (choice)
  bias_std: 0.025      # m, non-repeatable part: "repeatable to within roughly 5 centimeters"
  bias_tau_s: 5.0      # s, its correlation time (choice)
  jitter_std: 0.015    # m, white per-scan jitter
  yaw_bias_std: 0.02   # rad
  yaw_jitter_std: 0.01
