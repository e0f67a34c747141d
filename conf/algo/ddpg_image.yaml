# Baseline DDPG-Image: actor and critic on pixels, speed and last action, each through its
# own Fig. 10 feature extractor. No GVFs.
defaults:
  - ddpg_schema
  - _self_
name: ddpg_image
agent: ddpg_image
