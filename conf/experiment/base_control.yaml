# @package _global_
# The paper's base control (Table IV baseline): the 2-D hand location alone -> the 7 joints, one network per arm.
#   python -m ego_lightning.train +experiment=base_control [scale=...]
defaults:
  - override /data: robot_logs
  - override /model: manipulation
  - override /callbacks: sim_rollout

experiment: base_control
tags: [manipulation, base_control]
optimized_metric: val/joint_rmse
optimized_mode: min

model:
  variants: [base]

data:
  arm: both

trainer:
  max_epochs: ${scale.manipulation.epochs}

callbacks:
  sim_rollout:
    combinations:
      - {name: "Oracle perception + Base control", perception: oracle, control: base}
