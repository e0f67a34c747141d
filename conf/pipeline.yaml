# python -m gvfrl.pipeline   (make demo)   schema: gvfrl.pipeline.PipelineConfig
# The whole Jackal pipeline at demo scale: collect -> process -> GVF -> BCQ on psi -> evaluate.
# `+experiment=paper` switches to the paper's scale.
defaults:
  - pipeline_schema
  - _self_

out: outputs/demo
seed: 0
preview: true
train_roads: [circle, kidney, serpent]
directions: [ccw, cw]
seconds_per_bag: 45.0           # + 20% of that on the test carpet per (road, direction)
train_overrides:                # demo scale of conf/algo/gvf_bcq.yaml (paper sizes there)
  - algo.gvf.capacity=20000
  - algo.gvf.warmup=1000
  - algo.gvf.total_updates=4000
  - algo.gvf.batch_size=64
  - algo.gvf.light=true
  - algo.gvf.augment=[flip,shift,photometric]   # not the paper's flip alone: docs/results/augment_seeds
  - algo.gvf.data_passes=1.7     # read the data 1.7 times (the paper's ratio); 1 push/update would read 75%
  - algo.gvf.checkpoint_every=1000
  - algo.gvf.log_every=50
  - algo.bcq.total_updates=4000
  - algo.bcq.checkpoint_every=1000
  - algo.bcq.log_every=50
eval_roads: [rectangle_round]
eval_speeds: [0.4]
eval_directions: [ccw, cw]
eval_seconds: 90.0
methods: [gvf_bcq, mpc, pure_pursuit]
workers: 2
progress: true
notice: >-
  At this demo scale (5.6 min of data, 4,000 + 4,000 updates) GVF-BCQ completed the rounded
  rectangle in both directions for 9 of 10 training seeds on one demo dataset (19 of 20 runs,
  0.4 m/s, 90 s), with flip + shift + photometric augmentation and the GVF reading its data 1.7
  times (docs/results/demo_seeds). It is less reliable on other roads: the larger runs are in
  docs/results.md (python -m gvfrl.pipeline +experiment=results).

hydra:
  run:
    dir: ${out}/hydra
