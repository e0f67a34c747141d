# @package _global_
# The multi-seed TORCS-like comparison behind docs/results_torcs.md (issue 14): GVF-DDPG,
# DDPG-Image and DDPG-LowDim, three seeds each, with torcs_small's CPU sizes (light conv
# channels, batch 32, actor lr 1e-4 instead of the paper's 1e-6) and eight envs stepped
# together (algo.num_envs=8, frames_per_batch=8). Update-to-data ratio 1 (one update of each
# network per env frame, the paper's), so a run's cost is set by total_frames: about 25
# updates/s on one core of the 2-vCPU machine, i.e. ~4 min for 6,000 frames.
#   python -m gvfrl.train +experiment=torcs_results                       # 9 runs, 2 at a time
#   python -m gvfrl.train +experiment=torcs_results seed=1                # one seed's three agents
#   python -m gvfrl.train +experiment=torcs_results algo=gvf_ddpg_myopic,gvf_ddpg_single seed=0,1   # ablations
#   python -m gvfrl.plot <the multirun folder>                            # figures + findings table
defaults:
  - override /algo: gvf_ddpg
  - override /env: torcs
  - override /hydra/launcher: local
hydra:
  mode: MULTIRUN
  launcher:
    n_jobs: 2
  sweeper:
    params:
      algo: gvf_ddpg,ddpg_image,ddpg_lowdim
      seed: 0,1,2
algo:
  total_frames: 6000
  warmup: 1000
  capacity: 6000
  lr_actor: 0.0001
  batch_size: 32
  light: true
  num_envs: 8
  frames_per_batch: 8
  updates_per_frame: 1
  eval_every: 1000
  eval_max_steps: 200
  checkpoint_every: 2000
  torch_threads: 1
