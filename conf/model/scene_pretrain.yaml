# g's pretraining on where the scene's things are (ego_lightning.modules.scene_pretrain): the ImageNet stand-in.
# The backbone / autoencoder presets are the hand network's, so its g fits +experiment=hand_net_pg.
defaults:
  - backbone: cpu
  - autoencoder: cpu
  - _self_

_target_: ego_lightning.modules.scene_pretrain.ScenePretrainModule
_convert_: all
image_size: ${scale.image_size}
encoder: true                 # g whole: the trunk and the auto-encoder's encoder, the head on F (false: the trunk)
optimizer:
  lr: 0.002
  weight_decay: 0.0001
scheduler:
  name: onecycle
  pct_start: 0.15
