# The default algorithm of env=jackal (conf/train.yaml picks algo=${env}_default): GVF-BCQ.
# Naming env=torcs alone gives GVF-DDPG instead, so that `-m env=torcs algo=a,b algo.key=...`
# composes against an online schema (multirun checks the non-swept overrides first).
defaults:
  - gvf_bcq
  - _self_
