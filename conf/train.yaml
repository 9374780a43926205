# Primary config of `python -m ego_lightning.train`.
# Select an experiment with `+experiment=NAME` (it is deliberately not in this defaults list).
defaults:
  - _self_
  - scale: default
  - data: egohands
  - model: null
  - callbacks: default
  - logger: tensorboard
  - trainer: cpu
  - paths: default
  - hydra: default
  - debug: null
  - launcher: null

task_name: train
# Name of the experiment (each experiment file sets it); recorded in results.json.
experiment: none
tags: []

# Training seed (weights init, shuffling). The data's seed is separate: `data_seed`.
seed: 0
# Seed of the synthetic world and of the seeded splits (SPEC §3): a seed sweep trains and tests on the same data.
data_seed: 0

# The hand network that the regressor and the baselines read (their pipeline.upstream.hand_net): hand_net, or
# hand_net_pg (its g pretrained on the scene's objects, +experiment=pretrain_g, and frozen).
hand_net_experiment: hand_net

# The chaining of stages (ego_lightning.pipeline.prepare): upstream stages to reuse or train first, the feature
# cache, the run's stage-store key. Regressor experiments set `pipeline.upstream.hand_net`.
pipeline:
  _target_: ego_lightning.pipeline.prepare
  _partial_: true
  upstream: {}

train: true
test: true
# Resume from a checkpoint (e.g. .../checkpoints/last.ckpt).
ckpt_path: null
# Metric returned to Hydra sweepers (and monitored by the checkpoint callback).
optimized_metric: val/f_measure
optimized_mode: max
