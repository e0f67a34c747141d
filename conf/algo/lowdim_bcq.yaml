# The oracle ceiling (issue 26): BCQ whose state is the true [alpha, beta, last steer, last
# speed, speed] (the dataset's labels in training; in closed loop the simulator's values, or
# those of a localized pose with policy.localization.enabled=true). The BCQ sizes of GVF-BCQ:
# if this leaves the lane too, the limit is BCQ, the data or the reward, not the predictions.
defaults:
  - bcq_schema
  - _self_
name: lowdim_bcq
# the two labels of the state: [alpha, beta] (the appendix) or [alpha, beta_ahead] (a dataset
# processed or relabelled with beta_ahead_m; closed loop computes it at the dataset's distance)
lowdim_keys: [alpha, beta]
