# Hand representation network f = h∘g (paper §III-B): SSD with the conv auto-encoder between trunk and heads.
# Presets: model/backbone={cpu,paper}, model/autoencoder={cpu,paper}; the paper's model is both `paper`.
defaults:
  - backbone: cpu
  - autoencoder: cpu
  - _self_

_target_: ego_lightning.modules.hand_net.HandNetModule
_convert_: all
image_size: ${scale.image_size}     # (W, H) network input; other sizes are resized to it
detector:                           # torchvision SSD settings (SSD paper values)
  score_thresh: 0.01                # candidates kept before NMS
  nms_thresh: 0.45                  # per-class NMS
  topk_candidates: 400              # per class, before NMS
  detections_per_img: 200
  iou_thresh: 0.5                   # prior/ground-truth match
  neg_pos_ratio: 3.0                # hard negatives per positive
  negatives_per_empty_image: 16     # hardest background priors of a hand-free image (torchvision: 0)
optimizer:
  lr: 0.003
  weight_decay: 0.0005
scheduler:
  name: onecycle                    # onecycle | none
  pct_start: 0.15
score_threshold: null               # null: chosen on validation (SPEC §5); a number fixes it
threshold_candidates: null          # null: 0.05, 0.10, ..., 0.95
warm_start:                         # see HandNetModule: trunk+heads first, then the auto-encoder, then all
  bypass_epochs: ${scale.hand_net.bypass_epochs}
  recon_epochs: ${scale.hand_net.recon_epochs}
  recon_weight: 1.0
log_images: 4                       # validation images drawn to TensorBoard
