# @package _global_
# The SSD of "SSD with future annotations¹": the stage-1 hand network fine-tuned on future annotations (SPEC §2.1:
# the image of frame f-30 with the labels of frame f, from the all-frames folder) plus the extra labelled frames
# (the robot-camera set, current annotations, as the paper's 466 frames served both).
#   python -m ego_lightning.train +experiment=hand_net_future1      (ssd_future1 runs it through the stage store)
defaults:
  - hand_net
  - _self_

experiment: hand_net_future1
tags: [hand_net, ssd_future1]
hand_net_ckpt: null
pipeline:
  upstream:
    hand_net:                 # the weights it starts from
      experiment: ${hand_net_experiment}
      overrides: []
data:
  future_offset: 30
  robot_frames: true
model:
  warm_start:
    bypass_epochs: 0
    recon_epochs: 0
trainer:
  max_epochs: ${scale.ssd_future.finetune_epochs}
