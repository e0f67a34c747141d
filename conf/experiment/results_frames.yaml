# @package _global_
# Issue 26, the frame-lag fix (docs/results_readable.md, section 5): `results_readable` (the same
# 2 h dataset, lens, random walk, budgets, seeds and test grid) with the GVF predictor and its
# behaviour discriminator reading two stacked frames, the current one and the one 1 s earlier
# (algo.gvf.frame_lags=[0,10]): the road under the robot, which one forward frame cannot see at
# a corner, was in view a second before. Chosen on the validation roads by the readability
# instrument (beta_t 0.61 -> 0.81 with [0, 10]; [0, 10, 20] 0.79). E2E-BCQ is given the same
# two frames (algo.bcq.frame_lags), so the comparison stays like for like; the oracle reads no
# image and is `results_readable`'s.
defaults:
  - results_readable
  - _self_
out: outputs/results_frames
gvf_overrides:
  - algo.gvf.frame_lags=[0,10]
e2e_overrides:
  - algo.bcq.total_updates=20000
  - algo.bcq.batch_size=64
  - algo.bcq.light=true
  - algo.bcq.checkpoint_every=2500
  - algo.bcq.log_every=100
  - algo.bcq.frame_lags=[0,10]
