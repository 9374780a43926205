# @package _global_
# Baseline "Hand-crafted representation" (paper Tables I-III): KAZE objects + the present hands -> future boxes.
#   python -m ego_lightning.train +experiment=hand_crafted [scale=tiny|default|paper] [hand_net_ckpt=PATH]
defaults:
  - override /data: detections
  - override /model: hand_crafted

experiment: hand_crafted
tags: [baseline, hand_crafted]
hand_net_ckpt: null
pipeline:
  upstream:
    hand_net:
      experiment: ${hand_net_experiment}
      overrides: []
data:
  k: 1
  train_stride: ${scale.hand_crafted.train_stride}
trainer:
  max_epochs: ${scale.hand_crafted.epochs}
optimized_metric: val/loss
optimized_mode: min
