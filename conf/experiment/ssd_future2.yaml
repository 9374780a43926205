# @package _global_
# Baseline "SSD with future annotations²": as ssd_future1 with the SSD of hand_net_future2 (trained from scratch on
# future annotations, then fine-tuned).
defaults:
  - ssd_future1
  - _self_

experiment: ssd_future2
tags: [baseline, ssd_future2]
pipeline:
  upstream:
    future_hand_net:
      experiment: hand_net_future2
      overrides: []
model:
  variant: 2
