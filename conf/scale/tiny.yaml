# @package scale
# Seconds-sized data and schedules: any training experiment runs end to end in about a minute (smoke tests).
name: tiny
image_size: [128, 72]          # (W, H) of rendered frames and network input
egohands_frames_per_video: 4   # labelled frames per video (48 videos always, so MainSplit applies)
clips: 12                      # interaction clips
clip_frames: [60, 90]          # min, max frames per clip (30 fps)
val_clips: 2
test_clips: 4
logs: 4                        # robot logs
log_frames: 120
hand_net_epochs: 2
hand_net_bypass_epochs: 1      # warm start: auto-encoder left out
hand_net_recon_epochs: 0       # then the auto-encoder alone
regressor_epochs: 2
regressor_train_stride: 1
manipulation_epochs: 5
batch_size: 8
limit_batches: 1.0
