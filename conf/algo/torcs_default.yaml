# The default algorithm of env=torcs (conf/train.yaml picks algo=${env}_default): GVF-DDPG.
defaults:
  - gvf_ddpg
  - _self_
