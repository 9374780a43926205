# @package _global_
# Future regression from the K=10 most recent frames (paper Tables I-III, "Deep regressor K=10").
#   python -m ego_lightning.train +experiment=k10 [scale=tiny|default|paper] [hand_net_ckpt=PATH] [model/regressor=paper]
# Without hand_net_ckpt the hand network of this scale / seed / data_seed is reused from the stage store
# (paths.stage_store) or trained there first; "pipeline.upstream.hand_net.overrides=['model/backbone=paper']" changes it.
defaults:
  - override /data: features
  - override /model: regressor

experiment: k10
tags: [regressor, k10]
hand_net_ckpt: null
pipeline:
  upstream:
    hand_net:
      experiment: ${hand_net_experiment}
      overrides: []
data:
  k: 10
trainer:
  max_epochs: ${scale.regressor.epochs}
optimized_metric: val/loss
optimized_mode: min
