# @package scale
# The paper's counts: 48x100 labelled frames, 47 clips of 4-10 s (32 train / 15 test), 50 logs, 1280x720 frames.
name: paper
image_size: [1280, 720]
batch_size: 8
limit_batches: 1.0
egohands:
  frames_per_video: 100
videos:
  clips: 47
  clip_frames: [120, 300]
robot_logs:
  logs: 50
  log_frames: 1800
robot_frames:                  # labelled robot-camera frames for the hand network (oracle + IK episodes)
  episodes: 7                  # per task (7 x (30 + 45) every 10th frame = 525; the paper added 466)
  every: 10                    # every n-th frame of an episode
hand_net:
  epochs: 100
  bypass_epochs: 20            # warm start: auto-encoder left out
  recon_epochs: 5              # then the auto-encoder alone
regressor:
  epochs: 50
  train_stride: 1
  val_clips: 4
  test_clips: 15
hands_only:                    # baselines (paper §IV-B); their clip split is the regressor's
  epochs: 30
hand_crafted:
  epochs: 30
  train_stride: 1              # every window (KAZE runs on every kaze_every-th frame only)
  kaze_upscale: 1               # KAZE works at 1x the frame (benchmarks/kaze_recall.py)
  kaze_every: 30               # KAZE once a second of a clip, the latest find held in between (a pass: 0.4-1.3 s)
scene_pretrain:                # g's pretraining on the object set (+experiment=pretrain_g; hand_net_pg starts from it)
  epochs: 6
  clips: 500                   # x per_clip training frames, held in memory: 2,000 1280x720 frames are 5.5 GB
  per_clip: 4
  val_clips: 60                # x 4 frames each
  test_clips: 60
ssd_future:
  finetune_epochs: 10           # hand_net_future1/2: fine-tuning on future annotations
manipulation:
  epochs: 100
rollout:
  episodes: 20
  table4_episodes: 20           # seeded episodes per task and combination of +experiment=table4
  select_episodes: 20           # episodes of m's closed-loop checkpoint choice per validation epoch (seeds 900 on)
