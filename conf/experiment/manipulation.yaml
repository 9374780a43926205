# @package _global_
# The manipulation network m on the robot activity logs (paper §III-C), both arms, scored offline on held-out logs
# (joint RMSE, reach error vs IK and no-motion) and in the simulator every few epochs (sim-rollout callback).
#   python -m ego_lightning.train +experiment=manipulation [scale=tiny|default|paper] [model.target=absolute]
defaults:
  - override /data: robot_logs
  - override /model: manipulation
  - override /callbacks: sim_rollout

experiment: manipulation
tags: [manipulation]
optimized_metric: val/joint_rmse
optimized_mode: min

data:
  arm: both
  # Joint-noise augmentation (ego_lightning.data.robot_logs): copies of every training sample with Z_t
  # perturbed and Y_t re-projected, so m learns to come back to the operator's postures in closed loop.
  joint_noise_copies: 3
  joint_noise_std: 0.15

trainer:
  max_epochs: ${scale.manipulation.epochs}
