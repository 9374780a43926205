# @package _global_
# One batch of train/val/test, no checkpoints written by Lightning's fast_dev_run.
trainer:
  fast_dev_run: true
