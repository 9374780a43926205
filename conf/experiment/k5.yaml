# @package _global_
# Future regression with K=5 previous frames (paper Table I-III "Deep regressor K=5").
defaults:
  - override /data: videos
  - override /model: regressor

experiment: k5
data:
  k: 5
optimized_metric: val/loss
optimized_mode: min
