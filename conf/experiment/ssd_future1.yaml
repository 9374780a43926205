# @package _global_
# Baseline "SSD with future annotations¹" (paper Tables I-III; Table IV's "Base SSD"): the SSD of
# hand_net_future1 on frame t gives the boxes of t+30. The stage-1 hand network's logs give the no-motion reference.
#   python -m ego_lightning.train +experiment=ssd_future1 [scale=tiny|default|paper] [future_hand_net_ckpt=PATH]
defaults:
  - override /data: detections
  - override /model: ssd_future

experiment: ssd_future1
tags: [baseline, ssd_future1]
hand_net_ckpt: null
future_hand_net_ckpt: null
pipeline:
  upstream:
    hand_net:
      experiment: ${hand_net_experiment}
      overrides: []
    future_hand_net:
      experiment: hand_net_future1
      overrides: []
data:
  k: 1
model:
  variant: 1
trainer:
  max_epochs: 1
  limit_train_batches: 1       # nothing to train: one step, then validation chooses the threshold
optimized_metric: val/f_measure
optimized_mode: max
