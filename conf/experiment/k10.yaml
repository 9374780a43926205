# @package _global_
# Future regression with K=10 previous frames (paper Table I-III "Deep regressor K=10").
defaults:
  - override /data: videos
  - override /model: regressor

experiment: k10
data:
  k: 10
optimized_metric: val/loss
optimized_mode: min
