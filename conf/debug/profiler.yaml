# @package _global_
# Lightning's simple profiler; the report goes to <run dir>.
trainer:
  max_epochs: 1
  limit_train_batches: 10
  limit_val_batches: 2
  profiler:
    _target_: lightning.pytorch.profilers.SimpleProfiler
    dirpath: ${paths.output_dir}
    filename: profile
