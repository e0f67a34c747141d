# Ablation: GVF-DDPG with only the myopic prediction (gamma = 0).
defaults:
  - ddpg_schema
  - _self_
name: gvf_ddpg_myopic
agent: gvf_ddpg
gammas: [0.0]
