# `python -m ego_lightning.export ckpt_path=<regressor checkpoint or run dir> format=onnx output=DIR`: the
# perception as ONNX models (g, r+h, h) for ONNX Runtime (ego_lightning.deploy), checked against eager PyTorch.
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: export
experiment: export
seed: 0
ckpt_path: ???
format: onnx
output: ???
opset: 17
parity:
  frames: 16                # frames of one seeded synthetic clip at the network's size (> K)
  seed: 0
  task: push_trivet
  tolerance: 1.0e-4         # the largest absolute difference of the raw head outputs (and of g's map)
  threads: null             # ONNX Runtime intra-op threads (null: its default)
