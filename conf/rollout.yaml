# `python -m ego_lightning.rollout perception=... control=... task=... episodes=N`: score one combination of
# perception and control in the Baxter simulator (ego_lightning.sim) and write results.json.
# The episode settings (image size, Δ, alpha, servo gain, perception rate, IK plane, frames per task) are the
# shared `sim` node (conf/sim/default.yaml), the same the training-time sim-rollout callback uses:
# override them as `sim.<name>=...` (e.g. sim.servo_gain=0 sim.frames.push_trivet=240).
defaults:
  - _self_
  - scale: default
  - sim: default
  - paths: default
  - hydra: default

task_name: rollout
experiment: rollout_${perception}_${control}
seed: 1000                  # episode seeds are seed, seed+1, ..., seed+episodes-1
data_seed: 0

perception: oracle          # oracle | ours | no_motion (the present as the future) | ssd_future (Base SSD)
control: ours               # ours | base (control_ckpt: a manipulation checkpoint) | ik | hold
task: push_trivet           # push_trivet | clear_table | both
episodes: 20
# Without a path, the stage store's run of seed `stage_seed` at this scale is used (trained first if missing):
# perception ours|no_motion: `+experiment=k10` (and its hand network); control ours|base: `+experiment=manipulation
# model.variants=[ours,base]`. Each is printed with where it came from.
control_ckpt: null          # a manipulation checkpoint (+experiment=manipulation, base_control or table4)
perception_ckpt: null       # a future-regressor checkpoint (+experiment=k10); ssd_future: +experiment=hand_net_future1
stage_seed: 0               # the training seed of the stored stages
perception_backend: torch   # torch | onnx: ours/no_motion run by ONNX Runtime (exported once, beside the checkpoint)
videos: 2                   # first episodes per task written as mp4 under <run dir>/videos/ (with the predicted my_* boxes)

# `diagnose=true`: where the closed loop breaks (ego_lightning.sim.diagnose), link by link, instead of one
# combination: the hand network on the robot camera's frames, the future open loop on the robot camera and on the
# human clips of the same scripts, then the closed loop of each combination below (checkpoints as for a rollout).
diagnose: false
diagnose_settings:
  every: 10                 # detection scored on every n-th frame (the future link on every frame)
  combinations:
    - {name: "Ours", perception: ours, control: ours}
    - {name: "Our perception + Base control", perception: ours, control: base}
    - {name: "Our perception + IK", perception: ours, control: ik}
    - {name: "No-motion perception + Our control", perception: no_motion, control: ours}
    - {name: "Oracle perception + Our control", perception: oracle, control: ours}
    - {name: "Oracle perception + IK", perception: oracle, control: ik}
    - {name: "Oracle perception + hold still", perception: oracle, control: hold}
