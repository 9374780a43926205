# @package scale
# Sized so the main experiment (`make train`) fits its 20-minute budget on a 2-core CPU.
name: default
image_size: [256, 144]
egohands_frames_per_video: 30
clips: 200                     # interaction clips (the paper's set had 47: r overfits 28 training clips, see README)
clip_frames: [120, 240]
val_clips: 12
test_clips: 24
logs: 20
log_frames: 600
hand_net_epochs: 12
hand_net_bypass_epochs: 4      # warm start: auto-encoder left out
hand_net_recon_epochs: 1       # then the auto-encoder alone
regressor_epochs: 4
regressor_train_stride: 2      # every 2nd K-window per epoch: neighbours are near-copies, so half the time
manipulation_epochs: 30
batch_size: 16
limit_batches: 1.0
