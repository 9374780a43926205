model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch_{epoch:03d}"
  monitor: ${optimized_metric}
  mode: ${optimized_mode}
  save_last: false           # last.ckpt is `latest_checkpoint`'s: Lightning refreshes save_last only on a top-k save
  save_top_k: 1
  auto_insert_metric_name: false
latest_checkpoint:            # checkpoints/last.ckpt: the latest epoch, whatever the monitor says (what `ckpt_path=` resumes)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
model_summary:
  _target_: lightning.pytorch.callbacks.ModelSummary
  max_depth: 1
