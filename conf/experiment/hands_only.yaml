# @package _global_
# Baseline "Hands only" (paper Tables I-III): future boxes from the last K=10 frames' logged hand boxes.
#   python -m ego_lightning.train +experiment=hands_only [scale=tiny|default|paper] [hand_net_ckpt=PATH]
# The hand network is the stage store's (as for k10); its logs are computed once from the feature cache.
defaults:
  - override /data: detections
  - override /model: hands_only

experiment: hands_only
tags: [baseline, hands_only]
hand_net_ckpt: null
pipeline:
  upstream:
    hand_net:
      experiment: ${hand_net_experiment}
      overrides: []
data:
  k: 10
trainer:
  max_epochs: ${scale.hands_only.epochs}
optimized_metric: val/loss     # as the regressor: the checkpoint is chosen without labels
optimized_mode: min
