# @package _global_
# Ablation of `results_long` (GVF 50k + BCQ 50k, bf16, 1 h of data): the GVFs learn without
# off-policy correction (`algo.gvf.correction=none`: uniform batches, no rho), i.e. they predict
# under the behavior policy instead of tau. At this scale rho leaves about 2% of the buffer as
# the effective sample (docs/gvf.md, "How much of the data rho uses"); this run asks whether
# using all of it changes the predictions and GVF-BCQ. Compare with `results_long` on the same
# dataset and seed (docs/results.md). See also `results_correction_none` (10k updates).
defaults:
  - results_long
  - _self_
out: outputs/results_long_correction_none
methods: [gvf_bcq]
train_overrides:
  - algo.gvf.capacity=50000
  - algo.gvf.warmup=5000
  - algo.gvf.total_updates=50000
  - algo.gvf.batch_size=64
  - algo.gvf.light=true
  - algo.gvf.data_passes=1.7
  - algo.gvf.precision=bf16
  - algo.gvf.checkpoint_every=2500
  - algo.gvf.log_every=250
  - algo.gvf.correction=none
  - algo.bcq.total_updates=50000
  - algo.bcq.batch_size=64
  - algo.bcq.precision=bf16
  - algo.bcq.checkpoint_every=5000
  - algo.bcq.log_every=250
