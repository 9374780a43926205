# `python -m ego_lightning.predict input=<video file | frame folder | camera index> ckpt_path=... output=DIR`:
# the future hand boxes of a stream, frame by frame (ego_lightning.predict).
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: predict
experiment: predict
seed: 0
input: ???
ckpt_path: ???              # a regressor checkpoint or run dir (backend=torch), an export folder (backend=onnx)
output: ${paths.output_dir}  # predictions.jsonl, predictions.mp4, summary.json
backend: torch              # torch (eager) | onnx (ONNX Runtime + numpy: `python -m ego_lightning.export` first)
show_current: false         # also draw (and write) the current frame's detections
score_threshold: null       # null: the threshold chosen on the validation clips, stored with the checkpoint
live: null                  # null: a camera is live (frames arriving while busy are dropped), files are read whole
fps: null                   # a frame folder's rate (default 30)
threads: null               # torch / ONNX Runtime intra-op threads (null: the library's default)
video: true                 # write predictions.mp4
progress: true
