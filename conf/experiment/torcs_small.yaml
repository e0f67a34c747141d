# @package _global_
# A CPU-sized version of torcs_paper (what docs/results_torcs.md reports): light conv
# channels, batch 32, short warm-up, evaluation every 1000 frames on 200-step episodes, and
# an actor learning rate of 1e-4 instead of the paper's 1e-6 (with 1e-6 the actor cannot
# move in a few thousand updates).
defaults:
  - override /algo: gvf_ddpg
  - override /env: torcs
  - override /hydra/launcher: local
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algo: gvf_ddpg,ddpg_image,ddpg_lowdim,gvf_ddpg_myopic,gvf_ddpg_single
      seed: 0
algo:
  total_frames: 6000
  warmup: 1000
  capacity: 6000
  lr_actor: 0.0001
  batch_size: 32
  light: true
  eval_every: 1000
  eval_max_steps: 200
  checkpoint_every: 2000
