# @package _global_
# The SSD of "SSD with future annotations²": hand_net_future2_scratch fine-tuned the way hand_net_future1 is.
defaults:
  - hand_net_future1
  - _self_

experiment: hand_net_future2
tags: [hand_net, ssd_future2]
pipeline:
  upstream:
    hand_net:
      experiment: hand_net_future2_scratch
      overrides: []
