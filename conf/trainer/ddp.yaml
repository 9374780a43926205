# Lightning's own DDP. `ddp_spawn` keeps one Hydra run dir (plain `ddp` re-launches the script per rank).
# On CPU it uses the gloo backend; on GPUs set accelerator=gpu.
defaults:
  - default
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  start_method: spawn
  process_group_backend: null
  find_unused_parameters: true   # the hand network's warm start leaves parts unused in some epochs
accelerator: cpu
devices: 2
num_nodes: 1
sync_batchnorm: false
