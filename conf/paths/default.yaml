# Where things live. Runs go under outputs/; datasets and caches under data_dir.
# PROJECT_ROOT is set to the working directory by the entry points (ego_lightning.config.set_project_root).
root_dir: ${oc.env:PROJECT_ROOT,.}
data_dir: ${paths.root_dir}/data
outputs_dir: ${paths.root_dir}/outputs
# The stage store (SPEC §8): finished runs that other runs reuse, keyed by a config hash.
stage_store: ${paths.outputs_dir}/stages
output_dir: ${hydra:runtime.output_dir}
log_dir: ${paths.output_dir}
