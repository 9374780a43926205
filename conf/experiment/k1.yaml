# @package _global_
# Future regression with K=1 previous frames (paper Table I-III "Deep regressor K=1").
defaults:
  - override /data: videos
  - override /model: regressor

experiment: k1
data:
  k: 1
optimized_metric: val/loss
optimized_mode: min
