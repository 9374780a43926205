# `python -m ego_lightning.eval ckpt_path=...`: test a checkpoint on its stage's test split.
defaults:
  - _self_
  - scale: default
  - trainer: cpu
  - logger: null
  - callbacks: none
  - paths: default
  - hydra: default

task_name: eval
experiment: eval
seed: 0
data_seed: 0
ckpt_path: ???
split: test                 # test | val (the validation loop: thresholds chosen again, gathered under DDP)
data_overrides: {}
