# python -m gvfrl.process [key=value ...]   (schema: gvfrl.bags.config.ProcessConfig)
# Reads ROS1/ROS2 bags, resamples on a 10 Hz grid, labels alpha/beta from centre waypoints and
# writes the memory-mapped dataset of docs/conventions.md to `out` (atomically).
defaults:
  - process_schema
  - bags: jackal
  - _self_
  - override hydra/job_logging: stdout

inputs: [data/bags]            # .bag files, ROS2 bag folders, folders of them, or globs
out: data/dataset
overwrite: false
roads_file: null               # null: the roads.yaml in the bag folders (written by gvfrl.collect)
roads: []                      # [{pattern: "circle_*", waypoints: wp/circle.csv, crossing: false}]
workers: 0                     # 0 = min(2, number of bags); one process per bag
skip_bad_bags: false
skip_bad_frames: false         # true: corrupt frames / bad pose, action, IMU samples left out, counted
beta_ahead_m: 0.0              # > 0: also the label beta_ahead, the road angle this far ahead (m; not the appendix's)
relabel: false                 # true: add beta_ahead to the existing dataset `out` (poses re-read, no image decoded)
progress: true

grid:
  rate_hz: 10.0
  max_pose_gap_s: 1.0          # longer localization gaps split segments instead of being bridged
  camera_tolerance_s: 0.05     # no frame within this of a grid time = dropped frame (splits)
  min_segment_steps: 2
  max_action_age_s: 1.0

image:                         # paper: 1920x1080 -> centre 960x540 -> top 60 off -> /8 -> 120x60 gray
  width: 1920
  height: 1080
  crop_w: 960
  crop_h: 540
  top: 60
  factor: 8
  reduce: 0                    # libjpeg decode scale; 0 = largest exact (2 for the paper's crop)
  fast: true

checks:                        # value checks (docs/bags.md, "Integrity")
  max_pose_speed: 5.0          # m/s between consecutive poses (over max(dt, 1/rate_hz))
  max_pose_yaw_rate: 10.0      # rad/s, likewise
  max_abs_action: 10.0         # |steer| (rad) and |speed| (m/s)
  max_abs_imu: 1000.0          # |IMU field| (rad/s, m/s^2)

hydra:
  output_subdir: null
  run:
    dir: .
