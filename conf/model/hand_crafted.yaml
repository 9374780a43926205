# "Hand-crafted representation" (paper §IV-B): KAZE finds the task objects, the stage-1 detector the hands of the
# present frame; a 20-d state of hand-object offsets -> 5 FC layers -> the boxes of t+Δ.
_target_: ego_lightning.modules.future_boxes.HandCraftedModule
_convert_: all
k: 1
delta: ${data.delta}
widths: [64, 64, 32, 32]           # + the 20-wide output layer = 5 layers
kaze:                              # KazeObjectFinder keyword arguments (defaults measured: see its docstring)
  upscale: ${scale.hand_crafted.kaze_upscale}   # KAZE's working size: flat objects at 256x144 give few keypoints
kaze_every: ${scale.hand_crafted.kaze_every}    # KAZE on every n-th frame, the latest find held in between
kaze_cache: ${paths.data_dir}/cache/kaze     # the fitted finder and its finds, reused by every seed (null: off)
fit_every: 10                      # every 10th frame of the first fit_clips training clips teaches KAZE the looks
fit_clips: 40
presence_threshold: null
optimizer:
  lr: 0.003
  weight_decay: 0.0001
scheduler:
  name: onecycle
  pct_start: 0.1
hand_net_ckpt: null
score_threshold: null
threshold_candidates: null
figure_examples: 3
output_dir: ${paths.output_dir}
