# `python -m ego_lightning.rollout perception=... control=... task=... episodes=N`: score one combination of
# perception and control in the Baxter simulator (ego_lightning.sim) and write results.json.
defaults:
  - _self_
  - scale: default
  - paths: default
  - hydra: default

task_name: rollout
experiment: rollout_${perception}_${control}
seed: 1000                  # episode seeds are seed, seed+1, ..., seed+episodes-1
data_seed: 0

perception: oracle          # oracle | ours (perception_ckpt: a future-regressor checkpoint) | ssd_future (not yet)
control: ours               # ours | base (control_ckpt: a manipulation checkpoint) | ik | hold
task: push_trivet           # push_trivet | clear_table | both
episodes: 20
control_ckpt: null          # from `python -m ego_lightning.train +experiment=manipulation` (or base_control / table4)
perception_ckpt: null
image_size: ${scale.image_size}   # robot-camera frames (W, H) for the perception and the videos
delta: 30                   # Δ frames (1 s at 30 Hz): the horizon of the predicted future location
alpha: 0.1                  # low-pass of the commanded future pose per 30 Hz step (ego_lightning.sim.episode)
servo_gain: 0.1             # control=ours|base: image-space integral correction (ego_lightning.sim.policies; 0: off)
perception_every: 1         # run the perception every n control steps (the paper: ~10 Hz, i.e. 3)
ik_plane_height: 0.06       # control=ik: metres above the table top the 2-D target is back-projected onto
frames: {push_trivet: 300, clear_table: 360}   # episode length (control steps at 30 Hz) per task
videos: 2                   # first episodes per task written as mp4 under <run dir>/videos/
