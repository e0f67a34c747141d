# E2E-BCQ: BCQ on pixels, VAE/actor/critic sharing the Fig. 10 extractor; 10M updates (the
# same total budget as GVF-BCQ's 5M + 5M).
defaults:
  - bcq_schema
  - _self_
name: e2e_bcq
bcq:
  total_updates: 10000000
