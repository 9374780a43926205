# "SSD with future annotations" (paper §IV-B): the SSD the upstream stage trained on future annotations detects on
# frame t; its boxes are the prediction of t+Δ. Nothing is trained here; fitting chooses the threshold on validation.
_target_: ego_lightning.modules.future_boxes.FutureSSDModule
_convert_: all
k: 1
delta: ${data.delta}
variant: 1
hand_net_ckpt: null
score_threshold: null
threshold_candidates: null
figure_examples: 3
output_dir: ${paths.output_dir}
