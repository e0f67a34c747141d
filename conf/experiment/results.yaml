# @package _global_
# The larger experiment behind docs/results.md (about 3 hours of a 2-core CPU): all six training
# roads (29 min of random-walk data), GVF-BCQ against E2E-BCQ (equal total update budgets) for
# three training seeds on the one dataset, MPC (appendix-like and idealised) and pure pursuit on
# the three test roads and their damaged variants, both speeds and directions, 300 s runs as in
# the paper. Means with 95% CIs over seeds: <out>/results.md (gvfrl.evaluation.seed_report).
out: outputs/results
train_seeds: [0, 1, 2]
train_roads: [circle, rectangle, triangle, kidney, serpent, figure8]
seconds_per_bag: 120.0
train_overrides:
  - algo.gvf.capacity=50000
  - algo.gvf.warmup=5000
  - algo.gvf.total_updates=10000
  - algo.gvf.batch_size=64
  - algo.gvf.light=true
  - algo.gvf.data_passes=1.7       # the paper's ratio (5.1M pushes / ~2.9M transitions); push_per_update=1 would read 42%
  - algo.gvf.checkpoint_every=2500
  - algo.gvf.log_every=100
  - algo.bcq.total_updates=10000
  - algo.bcq.batch_size=64
  - algo.bcq.checkpoint_every=2500
  - algo.bcq.log_every=100
e2e_overrides:
  - algo.bcq.total_updates=20000
  - algo.bcq.batch_size=64
  - algo.bcq.light=true
  - algo.bcq.checkpoint_every=2500
  - algo.bcq.log_every=100
eval_roads: [rectangle_round, oval, complex, rectangle_round-D, oval-D, complex-D]
eval_speeds: [0.4, 0.25]
eval_directions: [ccw, cw]
eval_seconds: 300.0
methods: [gvf_bcq, e2e_bcq, mpc, mpc_ideal, pure_pursuit]
check_predictions: true        # the prediction check of each GVF-BCQ predictor
notice: ""                     # the demo's notice does not apply here
