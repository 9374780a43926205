# @package _global_
# Parallel local sweeps with Hydra's joblib launcher: `-m +launcher=joblib ...`.
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
    backend: loky
