# SLURM multirun, one job per GPU (hydra-submitit-launcher, extra "cluster"): each job of the
# sweep gets one GPU and trains there with device=cuda, e.g.
#   python -m gvfrl.train -m hydra/launcher=slurm_gpu device=cuda algo=gvf_bcq,e2e_bcq seed=0,1,2
# The submitit maintainers advise one srun task per job (no torchrun inside submitit).
defaults:
  - submitit_slurm
  - _self_
timeout_min: 1440
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 64
nodes: 1
partition: null
array_parallelism: 16
