# Baseline DDPG-LowDim: DDPG-Image plus [alpha, beta] in the state (training *and* test time).
defaults:
  - ddpg_schema
  - _self_
name: ddpg_lowdim
agent: ddpg_lowdim
