# @package _global_
# Ablation of `results` (10k GVF + 10k BCQ updates): the GVFs learn without off-policy
# correction (`algo.gvf.correction=none`: uniform batches, no rho), i.e. they predict under the
# behavior policy instead of tau. Why: with the random-walk data and tau = N(last action, 0.1^2),
# rho leaves about 2% of the buffer as the effective sample (docs/gvf.md, "How much of the data
# rho uses"); this run asks whether using all of it makes predictions and GVF-BCQ generalize to
# the test roads. Compare with `results` on the same dataset and seeds (docs/results.md).
defaults:
  - results
  - _self_
out: outputs/results_correction_none
methods: [gvf_bcq]
gvf_overrides:
  - algo.gvf.correction=none
