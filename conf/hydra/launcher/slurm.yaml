# SLURM multirun through submitit (hydra-submitit-launcher, extra "cluster").
# One job per (algo, seed); adjust partition/account to the cluster.
defaults:
  - submitit_slurm
  - _self_
timeout_min: 2880
cpus_per_task: 8
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null
array_parallelism: 32
