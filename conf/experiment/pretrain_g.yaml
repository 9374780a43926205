# @package _global_
# g pretrained on where the scene's objects and hands are: the stand-in for the paper's ImageNet-initialised SSD.
#   python -m ego_lightning.train +experiment=pretrain_g [scale=tiny|default]
# +experiment=hand_net_pg starts its g from this stage's checkpoint (found in, or trained into, the stage store).
defaults:
  - override /data: scene_objects
  - override /model: scene_pretrain

experiment: pretrain_g
tags: [pretrain_g]
trainer:
  max_epochs: ${scale.scene_pretrain.epochs}
optimized_metric: val/peak_px   # mean over kinds of the median distance from each kind's strongest cell
optimized_mode: min
