# @package _global_
# Issue 26's comparison with the readability fixes (docs/results_readable.md): 2 h of random-walk
# data (480 s a bag on the six training roads, both directions, + 20% on the test carpet) seen
# through a wider lens (camera.f = 500 px: both tape lines in view from 0.4 m ahead, the horizon
# inside the appendix's 60 dropped rows) and collected by a random walk that gives up a near
# target far off its heading (controller.skip_angle = 1.0 rad: no more turning on the spot at
# corners), choices made on the validation roads (hexagon, lshape, peanut). GVF-BCQ, the oracle
# (LowDim-BCQ) and E2E-BCQ at the budgets of `results` (10k + 10k / 20k), 3 training seeds,
# on the paper's grid of 300 s runs. MPC and pure pursuit see no image: their results are
# those of `results_long` (the same controllers, roads and grid).
defaults:
  - results
  - _self_
out: outputs/results_readable
seconds_per_bag: 480.0
camera:
  f: 500.0
controller:
  skip_angle: 1.0
methods: [lowdim_bcq, gvf_bcq, e2e_bcq]
