# python -m gvfrl.readability --config-name readability_torcs [key=value ...]
# The readability instrument on TORCS-like frames (issue 27, docs/results_torcs.md): rollouts of a
# noisy driver (pure pursuit of a wandering lateral offset, OU steering noise, random speed
# commands; gvfrl.evaluation.torcs_rollouts) recorded on the nine training tracks (the last 15%
# of each episode held out) and on the six test tracks, and GVF-DDPG's own predictor network
# (speed normalised by 1 / max_speed_kmh) regressed on alpha_t, beta_t and the rollouts'
# discounted returns at GVF-DDPG's five gammas. No flip: GVF-DDPG trains without it.
defaults:
  - readability
  - _self_

world: torcs
gammas: [0.0, 0.5, 0.9, 0.95, 0.97]
flip: false
torcs:
  train_roads: null          # null = the nine training tracks of envs/torcs
  eval_roads: null           # null = env.test_roads (the six test tracks)
  frames_per_road: 4000      # 10 Hz rows per training track (400 s of driving)
  eval_frames_per_road: 2000
  seed: 0

hydra:
  run:
    dir: outputs/readability_torcs/${now:%Y-%m-%d_%H-%M-%S}
