# @package _global_
# Table IV in the simulator: trains our manipulation network and the base control together (one network per arm
# each) and, at the end of training, scores the paper's four combinations plus the oracle upper bound on
# >= 20 seeded episodes per task. "Base SSD" is the SSD of hand_net_future1 (SSD with future annotations¹). The perception is
# the K=10 regressor of the same scale and seeds from the stage store (trained first if missing, its hand network
# too); callbacks.sim_rollout.perception_ckpt=PATH overrides it.
#   python -m ego_lightning.train +experiment=table4 [callbacks.sim_rollout.perception_ckpt=.../regressor.ckpt]
defaults:
  - override /data: robot_logs
  - override /model: manipulation
  - override /callbacks: sim_select

experiment: table4
tags: [manipulation, table4]
pipeline:
  upstream:
    regressor:
      experiment: k10
      overrides: [callbacks=default]
    future_hand_net:          # "Base SSD": SSD with future annotations¹
      experiment: hand_net_future1
      overrides: [callbacks=default]
# m's checkpoint: the epoch whose controls, ours and base alike, clear the table best with the oracle perception on
# episode seeds 900 on (ego_lightning.callbacks.sim_select); the rows below run on seeds 1000 on
optimized_metric: select/score
optimized_mode: max

model:
  variants: [ours, base]

data:
  arm: both
  # Joint-noise augmentation (ego_lightning.data.robot_logs): copies of every training sample with Z_t
  # perturbed and Y_t re-projected, so m learns to come back to the operator's postures in closed loop.
  joint_noise_copies: 3
  joint_noise_std: 0.15

trainer:
  max_epochs: ${scale.manipulation.epochs}

callbacks:
  sim_select:
    jobs: 2                   # the two controls' episodes in two one-thread job processes
    combinations:
      - {perception: oracle, control: ours}
      - {perception: oracle, control: base}
  sim_rollout:
    every_n_epochs: 0
    episodes: ${scale.rollout.table4_episodes}
    jobs: 2                   # the rows in two one-thread job processes: on 2 cores half the time of one after another
    combinations:
      - {name: "Base SSD + Base control", perception: ssd_future, control: base}
      - {name: "Base SSD + Our control", perception: ssd_future, control: ours}
      - {name: "Our perception + Base control", perception: ours, control: base}
      - {name: "Ours", perception: ours, control: ours}
      # references (not in the paper): the present as the future, and our perception driving IK
      - {name: "No-motion perception + Our control", perception: no_motion, control: ours}
      - {name: "Our perception + IK", perception: ours, control: ik}
      - {name: "Oracle perception + Our control", perception: oracle, control: ours}
      # references (not in the paper): PyBullet IK and a robot that never moves (so the score can fail)
      - {name: "Oracle perception + Base control", perception: oracle, control: base}
      - {name: "Oracle perception + IK", perception: oracle, control: ik}
      - {name: "Oracle perception + hold still", perception: oracle, control: hold}
