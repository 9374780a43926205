# @package _global_
# Future regression from the K=5 most recent frames (paper Tables I-III); everything else as +experiment=k10.
defaults:
  - k10

experiment: k5
tags: [regressor, k5]
data:
  k: 5
