# @package _global_
# The TORCS-like comparison at 50x the frames of torcs_results (issue 27, docs/results_torcs.md):
# 300,000 frames a run, the paper's 10k warm-up and 100k replay, eight envs stepped together,
# and an update-to-data ratio of 0.25 (2 updates after each 8-frame collector iteration, so
# 72,500 updates a run). Why 0.25: one GVF-DDPG update (predictor, discriminator, actor,
# critic; light networks, batch 32) takes 40-55 ms on one core of the 2-vCPU machine
# (bench_ddpg: 18-25 updates/s), so ratio 1 at 300k frames would take 3.3-4.6 h; at 0.25 a run
# is about 50-70 min of updates + 5 min of stepping + 5 min of evaluations, within the issue's
# "about 2 hours on one core" even beside another job. torcs_small's other CPU choices stay:
# light conv channels, batch 32, actor lr 1e-4 (the paper's 1e-6 does not move the actor).
# Evaluation every 25,000 frames on the six test tracks with the appendix's 1,200-step cap.
# Runs land in outputs/torcs_long/<algo.name>/seed<k>; rerunning a command resumes each run
# from its checkpoint (every 25,000 frames) and skips finished ones.
#   python -m gvfrl.train +experiment=torcs_long                                     # 3 agents x 3 seeds
#   python -m gvfrl.train +experiment=torcs_long algo=ddpg_lowdim seed=0             # one run
#   python -m gvfrl.train +experiment=torcs_long algo=gvf_ddpg_myopic,gvf_ddpg_single seed=0,1   # ablations
#   python -m gvfrl.plot outputs/torcs_long                                          # figures + findings
defaults:
  - override /algo: gvf_ddpg
  - override /env: torcs
  - override /hydra/launcher: local
hydra:
  mode: MULTIRUN
  launcher:
    n_jobs: 1
  sweep:
    dir: outputs/torcs_long
    subdir: ${algo.name}/seed${seed}
  sweeper:
    params:
      algo: gvf_ddpg,ddpg_image,ddpg_lowdim
      seed: 0,1,2
progress: false
algo:
  total_frames: 300000
  warmup: 10000
  capacity: 100000
  lr_actor: 0.0001
  batch_size: 32
  light: true
  num_envs: 8
  frames_per_batch: 8
  updates_per_frame: 0.25
  eval_every: 25000
  eval_max_steps: 1200
  log_every: 1000
  checkpoint_every: 25000
  torch_threads: 1
