# python -m gvfrl.train algo=<gvf|gvf_bcq|e2e_bcq|gvf_ddpg|...> env=<jackal|torcs> dataset=<folder>
defaults:
  - train_schema
  - env: jackal
  - algo: ${env}_default   # jackal: gvf_bcq, torcs: gvf_ddpg (conf/algo/<env>_default.yaml)
  - _self_

dataset: outputs/data/demo
seed: 0
resume: true
progress: true
device: auto        # auto | cpu | cuda | cuda:N (auto: CUDA when present)
compile: false      # torch.compile of the update step
cudagraphs: false   # CUDA graphs around the (compiled) update step; CUDA only

hydra:
  run:
    dir: outputs/train/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
