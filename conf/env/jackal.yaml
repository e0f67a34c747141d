# gvfrl/JackalLane-v0 (schema: gvfrl.config.JackalEnvConfig). Lengths m, speeds m/s.
defaults:
  - jackal_schema
  - _self_
road: rectangle_round
direction: ccw
max_speed: 0.6
time_limit: 300.0
