# gvfrl/JackalLane-v0 (schema: gvfrl.config.JackalEnvConfig). Lengths m, speeds m/s.
defaults:
  - jackal_schema
  - _self_
road: rectangle_round
direction: ccw
max_speed: 0.6
time_limit: 300.0
# The conditions of docs/simulator.md ("Conditions") are on by default; each has a switch:
#   scene.enabled=false (plain taped carpet), scene.lamps=0, scene.furniture=0, scene.boxes=0,
#   scene.cables=0, scene.seam_depth=0, effects.glare=0, effects.robot_shadow=0,
#   effects.motion_blur_s=0, effects.exposure_jump_hz=0, effects.shake=0
# (schemas: gvfrl.config.SceneSchema, gvfrl.config.EffectsConfig)
