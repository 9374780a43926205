# @package _global_
# The hand network on a pretrained, frozen g: g (trunk and encoder) from +experiment=pretrain_g, then only h trains.
#   python -m ego_lightning.train +experiment=hand_net_pg
#   python -m ego_lightning.train +experiment=k10 hand_net_experiment=hand_net_pg scale.regressor.epochs=16
# g learnt the objects there; trained on hands it washes them out of F (docs/figures.md, "An object-pretrained trunk").
# pretrained_g_ckpt=PATH gives the pretraining checkpoint instead of the stage store's.
defaults:
  - hand_net
  - _self_

experiment: hand_net_pg
tags: [hand_net, pretrained_g]
pretrained_g_ckpt: null
pipeline:
  upstream:
    pretrained_g:
      experiment: pretrain_g
      overrides: []           # e.g. [model/backbone=paper] with the same preset here
model:
  backbone:
    trunk_weights: stage      # the pretrained_g upstream's checkpoint
  pretrained_lr_scale: 0.0    # frozen, BatchNorm statistics included
