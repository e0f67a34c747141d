# gvfrl/TorcsLike-v0 (schema: gvfrl.config.TorcsEnvConfig). Speeds km/h.
defaults:
  - torcs_schema
  - _self_
roads: null            # null = every training track of envs/torcs
road_sampling: priority
max_steps: 1200
max_speed_kmh: 100.0
