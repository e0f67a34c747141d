# python -m gvfrl.train algo=<gvf|gvf_bcq|e2e_bcq|gvf_ddpg|...> env=<jackal|torcs> dataset=<folder>
defaults:
  - train_schema
  - env: jackal
  - algo: gvf_bcq
  - _self_

dataset: outputs/data/demo
seed: 0
resume: true
progress: true

hydra:
  run:
    dir: outputs/train/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
