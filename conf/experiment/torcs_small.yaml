# @package _global_
# A CPU-sized version of torcs_paper (what docs/results_torcs.md reports): light conv
# channels, batch 32, short warm-up, evaluation every 1000 frames on 200-step episodes.
defaults:
  - override /algo: gvf_ddpg
  - override /env: torcs
  - override /hydra/launcher: local
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algo: gvf_ddpg,gvf_ddpg_myopic,gvf_ddpg_single,ddpg_image,ddpg_lowdim
      seed: 0
algo:
  total_frames: 4000
  warmup: 1000
  capacity: 4000
  batch_size: 32
  light: true
  eval_every: 1000
  eval_max_steps: 200
  checkpoint_every: 2000
