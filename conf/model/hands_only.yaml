# "Hands only" (paper §IV-B): the hand network's logged boxes of the last K frames -> 7 FC layers with the
# manipulation network's widths -> the boxes of t+Δ, trained on the logs alone (no labels).
_target_: ego_lightning.modules.future_boxes.HandsOnlyModule
_convert_: all
k: ${data.k}
delta: ${data.delta}
widths: [32, 32, 32, 16, 16, 16]   # + the 20-wide output layer = 7 layers
presence_threshold: null           # null: the stage-1 hand network's validation threshold
ridge_alphas: [0.1, 1.0, 10.0, 100.0]
optimizer:
  lr: 0.003
  weight_decay: 0.0001
scheduler:
  name: onecycle
  pct_start: 0.1
hand_net_ckpt: null                # recorded by the pipeline
score_threshold: null              # null: chosen on the validation clips (SPEC §5)
threshold_candidates: null
figure_examples: 3
output_dir: ${paths.output_dir}
