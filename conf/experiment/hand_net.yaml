# @package _global_
# Stage 1: the hand representation network on EgoHands (synthetic by default; `data.root=` for the real set).
#   python -m ego_lightning.train +experiment=hand_net [scale=tiny|default|paper] [model/backbone=paper ...]
defaults:
  - override /model: hand_net

experiment: hand_net
tags: [hand_net]
optimized_metric: val/f_measure
optimized_mode: max

trainer:
  max_epochs: ${scale.hand_net.epochs}

data:
  train_transform:
    _target_: ego_lightning.data.transforms.SSDTrainTransform
    size: ${scale.image_size}
    photometric: jitter          # ColorJitter; "ssd" = RandomPhotometricDistort (permutes channels)
    photometric_p: 0.5
    expand_p: 0.3
    expand_max: 2.0
    crop_p: 0.5
    crop_min_scale: 0.3
    flip_p: 0.5
