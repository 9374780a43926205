# @package _global_
# The first step of "SSD with future annotations²": the hand network trained from scratch on future annotations
# only (the same schedule as stage 1); hand_net_future2 then fine-tunes it as hand_net_future1 fine-tunes stage 1.
defaults:
  - hand_net
  - _self_

experiment: hand_net_future2_scratch
tags: [hand_net, ssd_future2]
data:
  future_offset: 30
  robot_frames: false
