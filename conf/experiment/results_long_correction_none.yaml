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
gvf_overrides:
  - algo.gvf.correction=none
