# Unlabelled Baxter activity logs (SPEC §2.3), one arm's (Z_t, Y_t, Y_t+Δ) -> Z_t+Δ samples.
_target_: ego_lightning.data.robot_logs.RobotLogDataModule
root: null
arm: right
delta: 30
batch_size: 256
num_workers: 0
split_seed: ${data_seed}
skip_bad: false
synthetic:
  scale: ${scale}
  seed: ${data_seed}
  data_dir: ${paths.data_dir}
clip_to_limits: true
