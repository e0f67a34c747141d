# @package _global_
# Issue 26, the training-road fix (docs/results_readable.md, section 9): `results_frames` (the
# lens, random walk, budgets, seeds, two frames and test grid) with 2 h of data spread over the
# paper's six training roads and two generated ones whose corners turn both ways (skyline1,
# skyline2: gvfrl.sim.road_gen; 360 s a bag instead of 480, so the same 2 h), the label
# beta_ahead (the road angle 0.5 m ahead, which the camera sees; section 8) written by the
# process stage, and the GVF of section 8: cumulants [alpha, beta_ahead], four gammas, two
# frames, a target network for the bootstrap. Chosen on the validation roads (GVF-BCQ 2 of 24
# stops, seed 0, against 9-13 for every configuration on the paper roads' data); the oracle
# (LowDim-BCQ) keeps the appendix's [alpha, beta] state.
defaults:
  - results_frames
  - _self_
out: outputs/results_skyline
train_roads: [circle, rectangle, triangle, kidney, serpent, figure8, skyline1, skyline2]
seconds_per_bag: 360.0
beta_ahead_m: 0.5
# the closed-loop prediction check of results_frames stays on: it computes the Monte Carlo
# truth of beta_ahead at the predictor's own distance (session 18; section 9's runs were made
# before, with check_predictions=false, and scored by the readability instrument instead)
gvf_overrides:
  - algo.gvf.frame_lags=[0,10]
  - algo.gvf.gvf_target_rate=0.01
  - algo.gvf.cumulants=[alpha,beta_ahead]
