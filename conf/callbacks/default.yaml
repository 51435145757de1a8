# best.ckpt: the lowest validation AbsRel.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/AbsRel
  mode: min
  save_top_k: 1
  auto_insert_metric_name: false
# last.ckpt: the end of every epoch (for ckpt_path=... resume). Lightning's own save_last only refreshes last.ckpt
# when a best checkpoint is written, so it would silently hold the best epoch instead.
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  every_n_epochs: 1
  enable_version_counter: false
  auto_insert_metric_name: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
