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
  rectangle in both directions for 7 of 10 training seeds on one demo dataset (15 of 20 runs,
  0.4 m/s, 90 s), with flip + shift + photometric augmentation (0 of 10 with the paper's flip
  alone); docs/results/demo_seeds. Its road-angle predictions barely generalize at this scale;
  the larger runs are in docs/results.md (python -m gvfrl.pipeline +experiment=results).

hydra:
  run:
    dir: ${out}/hydra
