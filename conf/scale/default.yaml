# @package scale
# Sized so the main experiment (`make train`) fits its 20-minute budget on a 2-core CPU.
# One subtree per data kind (what its generator reads) and per stage (its schedule and splits): a stage's store
# key hashes the common keys, its own subtree and the subtrees of the data kinds it reads, nothing else.
name: default
image_size: [256, 144]         # (W, H) of rendered frames and network input
batch_size: 16
limit_batches: 1.0
egohands:
  frames_per_video: 30         # labelled frames per video (48 videos always)
videos:
  clips: 400                   # interaction clips (the paper's set had 47; with 200, r overfits and K=10 gains less, see README)
  clip_frames: [120, 240]      # min, max frames per clip (30 fps)
robot_logs:
  logs: 80                     # 48,000 frames (the paper's 50 logs held ~90,000); with 20, Oracle + Our control cleared 0.25
  log_frames: 600
robot_frames:                  # labelled robot-camera frames for the hand network (oracle + IK episodes)
  episodes: 7                  # per task (7 x (30 + 45) every 10th frame = 525; the paper added 466)
  every: 10                    # every n-th frame of an episode
hand_net:
  epochs: 12
  bypass_epochs: 4             # warm start: auto-encoder left out
  recon_epochs: 1              # then the auto-encoder alone
regressor:
  epochs: 4
  train_stride: 2              # every 2nd K-window per epoch: neighbours are near-copies, so half the time
  val_clips: 12
  test_clips: 24
hands_only:                    # baselines (paper §IV-B); their clip split is the regressor's
  epochs: 30
hand_crafted:
  epochs: 30
  train_stride: 1              # every window (KAZE runs on every kaze_every-th frame only)
  kaze_upscale: 2               # KAZE works at 2x the frame (benchmarks/kaze_recall.py)
  kaze_every: 30               # KAZE once a second of a clip, the latest find held in between (a pass: 0.4-1.3 s)
scene_pretrain:                # g's pretraining on the object set (+experiment=pretrain_g; hand_net_pg starts from it)
  epochs: 6
  clips: 1000                  # x per_clip training frames
  per_clip: 8
  val_clips: 60                # x 4 frames each
  test_clips: 60
ssd_future:
  finetune_epochs: 4           # hand_net_future1/2: fine-tuning on future annotations
manipulation:
  epochs: 10                   # m's closed-loop best is an early epoch (docs/figures.md, "Choosing m in closed loop")
rollout:
  episodes: 4                  # seeded episodes per task and combination of the training-time rollout callback
  table4_episodes: 20           # seeded episodes per task and combination of +experiment=table4
  select_episodes: 20           # episodes of m's closed-loop checkpoint choice per validation epoch (seeds 900 on)
