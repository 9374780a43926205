# @package _global_
# SLURM clusters through Hydra's submitit launcher: `-m +launcher=slurm hydra.launcher.partition=...`.
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    timeout_min: 240
    cpus_per_task: 8
    gpus_per_node: 1
    tasks_per_node: 1
    mem_gb: 32
    nodes: 1
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
