# @package _global_
# Issue 26, the configuration chosen on the validation roads in session 13
# (docs/results_readable.md, section 5): `results_frames` (two stacked frames, [0, 10]) with the
# GVF predicting at gamma 0 only, so psi = [alpha@0, beta@0, last steer, last speed, speed]:
# the oracle's state, read from the camera. On the validation roads (seed 0): 1 emergency stop
# in 12 runs, against 11 with the four gammas and 10 with one frame and four gammas. This is the
# paper's "myopic" ablation, not its multi-horizon method.
defaults:
  - results_frames
  - _self_
out: outputs/results_frames_myopic
methods: [gvf_bcq]
gvf_overrides:
  - algo.gvf.frame_lags=[0,10]
  - algo.gvf.gammas=[0.0]
