# The oracle ceiling (issue 26): BCQ whose state is the true [alpha, beta, last steer, last
# speed, speed] (the dataset's labels in training; in closed loop the simulator's values, or
# those of a localized pose with policy.localization.enabled=true). The BCQ sizes of GVF-BCQ:
# if this leaves the lane too, the limit is BCQ, the data or the reward, not the predictions.
defaults:
  - bcq_schema
  - _self_
name: lowdim_bcq
