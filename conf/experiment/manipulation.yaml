# @package _global_
# The manipulation network m on the robot activity logs (paper §III-C), both arms, scored offline on held-out logs
# (joint RMSE, reach error vs IK and no-motion) and in the simulator every few epochs (sim-rollout callback). The
# checkpoint kept is the epoch whose control, with the oracle perception, clears the table best on episode seeds 900
# on, which no evaluation uses (ego_lightning.callbacks.sim_select).
#   python -m ego_lightning.train +experiment=manipulation [scale=tiny|default|paper] [model.target=absolute]
defaults:
  - override /data: robot_logs
  - override /model: manipulation
  - override /callbacks: sim_select

experiment: manipulation
tags: [manipulation]
optimized_metric: select/score
optimized_mode: max

data:
  arm: both
  # Joint-noise augmentation (ego_lightning.data.robot_logs): copies of every training sample with Z_t
  # perturbed and Y_t re-projected, so m learns to come back to the operator's postures in closed loop.
  joint_noise_copies: 3
  joint_noise_std: 0.15

trainer:
  max_epochs: ${scale.manipulation.epochs}
