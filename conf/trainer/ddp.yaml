# Lightning's own DDP. `ddp_spawn` keeps one Hydra run dir (plain `ddp` re-launches the script per rank).
# On CPU it uses the gloo backend; on GPUs set accelerator=gpu.
defaults:
  - default
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  start_method: spawn
  process_group_backend: null
accelerator: cpu
devices: 2
num_nodes: 1
sync_batchnorm: false
