# Primary config of `python -m ego_lightning.tables` (`make tables`): the paper's Tables I-IV from runs that the
# command reuses or trains (ego_lightning/tables.py).
#   python -m ego_lightning.tables [scale=tiny|default|paper] [seeds=[0,1,2]] [methods=[k1,k10]] [run=false]
#                                  [overrides=[trainer=gpu]] [table4.run=false] [outputs=outputs/multirun/<sweep>]
defaults:
  - _self_
  - scale: default
  - paths: default

# Training seeds of every method (each run: `python -m ego_lightning.train +experiment=M seed=S ...`).
seeds: [0, 1, 2]
# `scale: <name>` in the defaults above: the scale preset (conf/scale/<name>.yaml) every run is composed with
# (`scale=tiny`); its per-key changes go to the runs through `overrides`, e.g. "overrides=['scale.hand_net.epochs=1']".
# Seed of the synthetic world and the splits; results of another data seed are left out.
data_seed: 0
# Experiments (conf/experiment/<name>.yaml) of the Tables I-III rows, in the paper's order.
methods: [hand_crafted, hands_only, ssd_future1, ssd_future2, k1, k5, k10]
# Table IV: the closed loop in the simulator (`+experiment=table4`: our manipulation network and the base control,
# scored on seeded episodes per task and combination). run=false: no Table IV runs (its files say "not yet").
table4:
  run: true
  seeds: [0]
  experiment: table4
# true: reuse the finished runs (stage store) and train the missing ones, in-process; false: only read `outputs`.
run: true
# Trainings at once (run=true), each in its own process with cpus // jobs torch threads, its output in
# <tables_dir>/logs/jobs/<run>.log. 2: on a 2-core CPU two one-thread jobs do more than one two-thread job, most
# where a run is single-threaded (KAZE, the simulator) (README, "The tables"); 1: one after another in this process.
jobs: 2
# Extra overrides given to every run (and, through the pipeline, its scale to the upstream stages), e.g.
# "overrides=['scale.hand_net.epochs=1','scale.regressor.epochs=1']" or overrides=[trainer=gpu].
overrides: []
# Shares of a from-nothing `make tables` (default scale, 3 seeds; minutes): compute.md sums the recorded wall time of
# each share's runs and of the upstream stages they trained first (the stage-1 hand networks are in the K sweep's).
budgets:
  K sweep: {minutes: 60, experiments: [hand_net, k1, k5, k10]}
  Hands only: {minutes: 20, experiments: [hands_only]}
  Hand-crafted: {minutes: 15, experiments: [hand_crafted]}
  SSD future 1: {minutes: 15, experiments: [hand_net_future1, ssd_future1]}
  SSD future 2: {minutes: 40, experiments: [hand_net_future2_scratch, hand_net_future2, ssd_future2]}
  Table IV: {minutes: 35, experiments: [table4]}
# Folder of runs that run=false reads (every results.json below it).
outputs: ${paths.outputs_dir}
# Where table{1,2,3,4}.{md,csv,tex,png} and tables.json are written; runs that train nothing (train=false) go to
# <tables_dir>/runs/<scale>/<experiment>/seed<S>, the others to the stage store (paths.stage_store).
tables_dir: ${paths.outputs_dir}/tables

hydra:
  run:
    dir: ${tables_dir}/logs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
