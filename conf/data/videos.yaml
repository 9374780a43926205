# Unlabelled first-person interaction videos (SPEC §2.2) as K-frame windows with the t+Δ target.
_target_: ego_lightning.data.videos.InteractionVideoDataModule
root: null
k: 10
delta: 30
delta_from: window_end      # the paper; window_start = the authors' Caffe code
stride: 1
first_frame: 9               # the newest input of each clip's first window (at least K-1): 9 = the K sweep's largest K
                             # less one, so K = 1, 5 and 10 (and the baselines) train and are scored on the same frames
image_size: ${scale.image_size}
n_test: ${scale.regressor.test_clips}
n_val: ${scale.regressor.val_clips}
split_seed: ${data_seed}
batch_size: ${scale.batch_size}
num_workers: 0
cache_dir: ${paths.data_dir}/cache/decoded
skip_bad: false
synthetic:
  scale: ${scale}
  seed: ${data_seed}
  data_dir: ${paths.data_dir}
