# Ablation: GVF-DDPG with a single horizon (gamma = 0.95).
defaults:
  - ddpg_schema
  - _self_
name: gvf_ddpg_single
agent: gvf_ddpg
gammas: [0.95]
