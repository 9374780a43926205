# @package scale
# Sized so the main experiment (`make train`) fits its 20-minute budget on a 2-core CPU.
name: default
image_size: [256, 144]
egohands_frames_per_video: 30
clips: 47
clip_frames: [120, 240]
val_clips: 4
test_clips: 15
logs: 20
log_frames: 600
hand_net_epochs: 12
hand_net_bypass_epochs: 4      # warm start: auto-encoder left out
hand_net_recon_epochs: 1       # then the auto-encoder alone
regressor_epochs: 10
manipulation_epochs: 30
batch_size: 16
limit_batches: 1.0
