# @package scale
# Seconds-sized data and schedules: any training experiment runs end to end in about a minute (smoke tests).
name: tiny
image_size: [128, 72]          # (W, H) of rendered frames and network input
batch_size: 8
limit_batches: 1.0
egohands:
  frames_per_video: 4          # labelled frames per video (48 videos always, so MainSplit applies)
videos:
  clips: 12                    # interaction clips
  clip_frames: [60, 90]        # min, max frames per clip (30 fps)
robot_logs:
  logs: 4                      # robot logs
  log_frames: 120
robot_frames:                  # labelled robot-camera frames for the hand network (oracle + IK episodes)
  episodes: 1                  # per task
  every: 6                     # every n-th frame of an episode (2 x 15 frames)
  episode_frames: 90           # short episodes (absent: the tasks' default lengths)
hand_net:
  epochs: 2
  bypass_epochs: 1             # warm start: auto-encoder left out
  recon_epochs: 0              # then the auto-encoder alone
regressor:
  epochs: 2
  train_stride: 1
  val_clips: 2
  test_clips: 4
hands_only:                    # baselines (paper §IV-B); their clip split is the regressor's
  epochs: 2
hand_crafted:
  epochs: 2
  train_stride: 1              # every window (KAZE runs on every kaze_every-th frame only)
  kaze_upscale: 4               # KAZE works at 4x the frame (benchmarks/kaze_recall.py)
  kaze_every: 5
scene_pretrain:                # g's pretraining on the object set (+experiment=pretrain_g; hand_net_pg starts from it)
  epochs: 1
  clips: 6                     # x per_clip training frames
  per_clip: 4
  val_clips: 2                 # x 4 frames each
  test_clips: 2
ssd_future:
  finetune_epochs: 1           # hand_net_future1/2: fine-tuning on future annotations
manipulation:
  epochs: 5
rollout:
  episodes: 2
  table4_episodes: 1           # seeded episodes per task and combination of +experiment=table4
  select_episodes: 1           # episodes of m's closed-loop checkpoint choice per validation epoch (seeds 900 on)
