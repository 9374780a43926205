# The future regression network r (paper §III-B, SPEC §4) with the frozen hand network g, h.
# Presets: model/regressor={cpu,paper} (widths, like the hand network's cpu / paper presets).
defaults:
  - regressor: cpu
  - _self_

_target_: ego_lightning.modules.regressor.FutureRegressorModule
_convert_: all
k: ${data.k}
delta: ${data.delta}
hand_net_ckpt: null          # recorded by the pipeline (top-level `hand_net_ckpt=` or the stage store)
optimizer:
  lr: 0.001
  weight_decay: 0.0001
scheduler:
  name: onecycle             # onecycle | none
  pct_start: 0.1
score_threshold: null        # null: each method's threshold chosen on the validation clips (SPEC §5)
threshold_candidates: null   # null: 0.05, 0.10, ..., 0.95
figure_examples: 3           # rows of the Fig. 5-like test figure
figure_inputs: 3             # input frames shown per row (of the K)
output_dir: ${paths.output_dir}
head_loss_weight: 0.0        # > 0: add h's disagreement on the predicted and the true future map (not in the paper)
future_head: false           # true: a copy of h learns beside r to read r's maps, and reads them (not in the paper;
                             # no labels: it learns what h says on the true future map; docs/figures.md, "A head for r's maps")
future_head_lr_scale: 0.3    # the future head's learning rate as a share of r's (it starts from h's weights)
future_head_windows: 4       # it trains on the first n windows of each batch (null: all; its step costs more than r's)
