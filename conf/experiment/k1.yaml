# @package _global_
# Future regression from the K=1 most recent frames (paper Tables I-III); everything else as +experiment=k10.
defaults:
  - k10

experiment: k1
tags: [regressor, k1]
data:
  k: 1
