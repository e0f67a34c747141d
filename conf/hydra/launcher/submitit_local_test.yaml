# submitit's local executor (hydra-submitit-launcher): the SLURM launcher's code path run on
# this machine, one process per job; for testing a sweep before sending it to a cluster.
defaults:
  - submitit_local
  - _self_
timeout_min: 30
cpus_per_task: 1
gpus_per_node: 0
tasks_per_node: 1
nodes: 1
