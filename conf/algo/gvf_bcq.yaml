# GVF-BCQ: 5M GVF updates, then 5M BCQ updates on psi (paper). Sizes from the appendix.
defaults:
  - bcq_schema
  - _self_
name: gvf_bcq
