# @package _global_
# The appendix's comparison: five agents x five seeds at the paper's settings, as a Hydra
# multirun (python -m gvfrl.train +experiment=torcs_paper). Needs the primary config to
# have `algo` and `env` in its defaults list. Add hydra/launcher=slurm for a cluster.
defaults:
  - override /algo: gvf_ddpg
  - override /env: torcs
  - override /hydra/launcher: local
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      algo: gvf_ddpg,gvf_ddpg_myopic,gvf_ddpg_single,ddpg_image,ddpg_lowdim
      seed: 0,1,2,3,4
algo:
  total_frames: 1000000
keep_freed_memory: true  # gvfrl.malloc: faster updates with the paper-sized networks
