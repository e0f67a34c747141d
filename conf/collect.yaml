# python -m gvfrl.collect [key=value ...]   (schema: gvfrl.bags.config.CollectConfig)
# Drives the simulated Jackal under the random-walk controller and writes real bags.
defaults:
  - collect_schema
  - bags: jackal
  - _self_
  - override hydra/job_logging: stdout

out: data/bags
overwrite: false
world: jackal
roads: []                     # empty = the world's training roads
directions: [ccw, cw]
seconds_per_bag: 20.0         # paper: 30 min to 2 h per bag; small for the demo
test_carpet_fraction: 0.2     # share of the data driven on the test roads' carpet
format: ros1                  # ros1 (.bag) | ros2_sqlite3 | ros2_mcap
camera_rate_hz: 10.0
camera_drop_prob: 0.0
imu_rate_hz: 10.0
jpeg_quality: 90              # JPEG encoding of full-HD frames dominates collection time
max_speed: 0.6
random_start: true
truth: true                   # <bag>.truth.npz: the simulator's true alpha, beta, speed per step
seed: 0
progress: true
workers: 0                    # bags collected at once (0 = min(2, CPUs, bags)); the same files as 1

localization:                 # AMCL-like: irregular < 10 Hz, repeatable ~5 cm error (a map-fixed field)
  rate_hz: 7.0
  rate_jitter: 0.5
  bias_std: 0.035
  bias_scale_m: 3.0
  jitter_std: 0.005
  yaw_bias_std: 0.02
  yaw_jitter_std: 0.005
  latency_s: 0.03

controller:                   # random-walk controller (eqs. 9-12); 25 cm / 5 cm avoid orbiting a target
  target_spacing: 0.25
  reach: 0.05
  pos_step: 0.02
  pos_clip: 0.3
  speed_step: 0.02

expert:                       # the expert's centre waypoints (written to <out>/waypoints/)
  offset_std: 0.015
  spacing_min: 0.02
  spacing_max: 0.08
  overlap: 0.1
  noise_std: 0.001
  min_spacing: 0.025

hydra:
  output_subdir: null
  run:
    dir: .
