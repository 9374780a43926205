# The default callbacks plus closed-loop rollouts in the Baxter simulator (ego_lightning.callbacks.sim_rollout).
defaults:
  - default

sim_rollout:
  _target_: ego_lightning.callbacks.sim_rollout.SimRollout
  every_n_epochs: 10          # also always at the end of training; 0: only at the end
  episodes: ${scale.rollout.episodes}   # seeded episodes per task and combination
  tasks: [push_trivet, clear_table]
  seed: 1000                  # episode seeds are seed, seed+1, ...
  image_size: ${scale.image_size}
  delta: ${data.delta}
  alpha: 0.1                  # low-pass of the commanded future pose (ego_lightning.sim.episode)
  servo_gain: 0.1             # control ours|base: image-space integral correction (ego_lightning.sim.policies; 0: off)
  perception_every: 1         # run the perception every n control steps (the paper: ~10 Hz, i.e. 3)
  frames: {push_trivet: 300, clear_table: 360}   # episode length (control steps at 30 Hz) per task
  videos: 2                   # first episodes per task written as mp4 (+ TensorBoard video) at the final rollout
  perception_ckpt: null       # a future-regressor checkpoint for perception=ours rows
  ik_plane_height: ${model.ik_plane_height}
  out_dir: ${paths.output_dir}   # mp4 files go to <out_dir>/sim_rollout/
  combinations:               # control "ours"/"base" = the module being trained
    - {name: "Oracle perception + Our control", perception: oracle, control: ours}
