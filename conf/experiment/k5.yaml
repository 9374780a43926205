# @package _global_
# Future regression from the K=5 most recent frames (paper Tables I-III, "Deep regressor K=5").
#   python -m ego_lightning.train +experiment=k5 [scale=tiny|default|paper] [hand_net_ckpt=PATH] [model/regressor=paper]
# Without hand_net_ckpt the hand network of this scale / seed / data_seed is reused from the stage store
# (paths.stage_store) or trained there first; "upstream_resolver.overrides=['model/backbone=paper','model/autoencoder=paper']" changes it.
defaults:
  - override /data: features
  - override /model: regressor

experiment: k5
tags: [regressor, k5]
hand_net_ckpt: null
upstream_resolver:
  _target_: ego_lightning.utils.stages.resolve_hand_net
  _partial_: true
  experiment: hand_net
  overrides: []
data:
  k: 5
trainer:
  max_epochs: ${scale.regressor.epochs}
optimized_metric: val/loss
optimized_mode: min
