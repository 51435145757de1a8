# Where things live. output_dir is the Hydra run directory of the current job.
root_dir: ${oc.env:MIXDEPTH_ROOT,.}
data_dir: ${oc.env:MIXDEPTH_DATA,${paths.root_dir}/data}
log_dir: ${paths.root_dir}/logs
output_dir: ${hydra:runtime.output_dir}
