# The default callbacks plus closed-loop rollouts in the Baxter simulator (ego_lightning.callbacks.sim_rollout).
# The episode settings (image size, Δ, alpha, servo gain, ...) are the shared `sim` node (conf/sim/default.yaml);
# override them as `sim.<name>=...`.
defaults:
  - default
  - /sim: default

sim_rollout:
  _target_: ego_lightning.callbacks.sim_rollout.SimRollout
  every_n_epochs: 10          # also always at the end of training; 0: only at the end
  episodes: ${scale.rollout.episodes}   # seeded episodes per task and combination
  tasks: [push_trivet, clear_table]
  seed: 1000                  # episode seeds are seed, seed+1, ...
  settings: ${sim}
  videos: 2                   # first episodes per task written as mp4 (+ TensorBoard video) at the final rollout
  perception_ckpt: null       # a future-regressor checkpoint for perception=ours rows
  ssd_future_ckpt: null       # a future-annotation SSD (hand_net_future1) for perception=ssd_future rows
  out_dir: ${paths.output_dir}   # mp4 files and final.json go to <out_dir>/sim_rollout/
  jobs: 1                     # combinations run side by side in this many job processes (one thread each)
  combinations:               # control "ours"/"base" = the module being trained
    - {name: "Oracle perception + Our control", perception: oracle, control: ours}
