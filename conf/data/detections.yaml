# Interaction videos (SPEC §2.2) as K-windows of detection logs: the stage-1 hand network's top box per class on
# every frame (computed by the pipeline from the regressor's feature cache), the input of the box-level baselines.
# The clip split is the regressor's (same n_test / n_val / split_seed), so every method is tested on the same clips.
_target_: ego_lightning.data.detections.DetectionWindowDataModule
logs_dir: null               # set by the pipeline (inside the feature cache of the stage-1 hand network)
method_logs_dir: null        # set by the pipeline for the SSD-future baselines (the future SSD on val/test frames)
features_dir: null           # set by the pipeline
root: null                   # an interaction-video folder; null = the synthetic clips
k: 10
delta: 30
delta_from: window_end
train_stride: 1
eval_stride: 1
first_frame: 9               # the newest input of each clip's first window (at least K-1): 9 = the K sweep's largest K
                             # less one, so K = 1, 5 and 10 (and the baselines) train and are scored on the same frames
n_test: ${scale.regressor.test_clips}
n_val: ${scale.regressor.val_clips}
split_seed: ${data_seed}
batch_size: 1024             # windows are tiny ([K, 4, 5]): big batches keep the steps few
num_workers: 0
cache_dir: ${paths.data_dir}/cache/features   # the regressor's feature caches (shared, reused)
feature_dtype: float16
feature_batch_size: 32
skip_bad: false
synthetic:
  scale: ${scale}
  seed: ${data_seed}
  data_dir: ${paths.data_dir}
