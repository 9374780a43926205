# Interaction videos (SPEC §2.2) as K-windows of cached hand-network features F = g(X) (the regressor's input).
_target_: ego_lightning.data.features.FeatureWindowDataModule
features_dir: null         # the feature cache folder; set by the pipeline (ego_lightning.pipeline.feature_step)
root: null                   # an interaction-video folder; null = the synthetic clips
k: 10
delta: 30
delta_from: window_end       # the paper; window_start = the authors' Caffe code
train_stride: ${scale.regressor.train_stride}   # every n-th window per training epoch
eval_stride: 1
first_frame: 9               # the newest input of each clip's first window (at least K-1): 9 = the K sweep's largest K
                             # less one, so K = 1, 5 and 10 (and the baselines) train and are scored on the same frames
n_test: ${scale.regressor.test_clips}
n_val: ${scale.regressor.val_clips}
split_seed: ${data_seed}
batch_size: ${scale.batch_size}
num_workers: 0
cache_dir: ${paths.data_dir}/cache/features   # one folder per (g weights, data, frame size)
feature_dtype: float16
feature_batch_size: 32
skip_bad: false
synthetic:
  scale: ${scale}
  seed: ${data_seed}
  data_dir: ${paths.data_dir}
