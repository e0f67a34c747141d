# @package _global_
# The issue-14 scale of the Jackal experiment: 1 h of random-walk data (240 s a bag on the six
# training roads, both directions, both carpets), GVF 50k + BCQ 50k updates against E2E-BCQ with
# the same total budget (100k), bf16 autocast (AMX/AVX512-BF16 CPUs and GPUs; light networks as
# in `results`), on the grid of `results`. Per training seed on one core of the 2-vCPU machine
# (the other busy), measured: GVF-BCQ 51 min (GVF 2,611 s + BCQ 451 s), E2E-BCQ about 1 h 50 min
# at ~15.5 updates/s, plus about 5 min of evaluation each (docs/results.md). Seeds can be added later:
# train_seeds=[0] now, train_seeds=[0,1,2] later trains only the new ones.
defaults:
  - results
  - _self_
out: outputs/results_long
seconds_per_bag: 240.0
train_overrides:
  - algo.gvf.capacity=50000
  - algo.gvf.warmup=5000
  - algo.gvf.total_updates=50000
  - algo.gvf.batch_size=64
  - algo.gvf.light=true
  - algo.gvf.data_passes=1.7       # the paper's ratio: 1.7 passes over the data within the run
  - algo.gvf.precision=bf16
  - algo.gvf.checkpoint_every=2500
  - algo.gvf.log_every=250
  - algo.bcq.total_updates=50000
  - algo.bcq.batch_size=64
  - algo.bcq.precision=bf16
  - algo.bcq.checkpoint_every=5000
  - algo.bcq.log_every=250
e2e_overrides:
  - algo.bcq.total_updates=100000
  - algo.bcq.batch_size=64
  - algo.bcq.light=true
  - algo.bcq.precision=bf16
  - algo.bcq.checkpoint_every=2500
  - algo.bcq.log_every=250
