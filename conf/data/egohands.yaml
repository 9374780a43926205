# EgoHands (SPEC §2.1). `data.root=/path/to/egohands_data` reads a real download; null = synthetic.
_target_: ego_lightning.data.egohands.EgoHandsDataModule
root: null
all_frames_dir: null        # every frame of each video (future annotations); synthetic: <root>/all_frames
extra_roots: []             # e.g. the paper's 466 extra labelled frames, same layout
robot_frames: true          # add the simulator's labelled robot-camera frames (scale.robot_frames; seeds < 1000)
image_size: ${scale.image_size}
batch_size: ${scale.batch_size}
num_workers: 0
train_transform: null
future_offset: 0            # 30 = "future annotations": image of f-30 with the labels of f
skip_bad: false
split_seed: ${data_seed}
synthetic:
  scale: ${scale}
  seed: ${data_seed}
  data_dir: ${paths.data_dir}
