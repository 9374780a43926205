# g's object set (ego_lightning.data.scene_objects): frames of interaction clips drawn from seeds no dataset uses
# (2**31 and up), labelled with every object's and hand's box; drawn in memory, the same bytes for the same keys.
_target_: ego_lightning.data.scene_objects.SceneObjectsDataModule
image_size: ${scale.image_size}
clips: ${scale.scene_pretrain.clips}
per_clip: ${scale.scene_pretrain.per_clip}
val_clips: ${scale.scene_pretrain.val_clips}
test_clips: ${scale.scene_pretrain.test_clips}
clip_frames: ${scale.videos.clip_frames}
seed_base: 2147483648         # 2**31
hands: true                   # false: the training frames carry the objects' boxes only (as from ImageNet)
batch_size: 32
num_workers: 0
