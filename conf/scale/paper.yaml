# @package scale
# The paper's counts: 48x100 labelled frames, 47 clips of 4-10 s (32 train / 15 test), 50 logs, 1280x720 frames.
name: paper
image_size: [1280, 720]
egohands_frames_per_video: 100
clips: 47
clip_frames: [120, 300]
val_clips: 4
test_clips: 15
logs: 50
log_frames: 1800
hand_net_epochs: 100
hand_net_bypass_epochs: 20      # warm start: auto-encoder left out
hand_net_recon_epochs: 5       # then the auto-encoder alone
regressor_epochs: 50
regressor_train_stride: 1
manipulation_epochs: 100
batch_size: 8
limit_batches: 1.0
