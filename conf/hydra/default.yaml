# Run dirs under outputs/; multirun sweeps under outputs/multirun/ (SPEC §8).
run:
  dir: ${paths.outputs_dir}/runs/${experiment}/${now:%Y-%m-%d_%H-%M-%S}_${seed}
sweep:
  dir: ${paths.outputs_dir}/multirun/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${experiment}_seed${seed}
job:
  chdir: false
job_logging:
  handlers:
    file:
      filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
