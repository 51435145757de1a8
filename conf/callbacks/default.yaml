# best.ckpt: the lowest validation AbsRel.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best
  monitor: val/AbsRel
  mode: min
  save_top_k: 1
  auto_insert_metric_name: false
  # Replace best.ckpt in place (never best-v1.ckpt beside a stale best.ckpt).
  enable_version_counter: false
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
# last.ckpt also every N optimiser steps within an epoch, so a pre-empted job loses at most N steps (a paper run's
# epoch is about 5,000 steps). null or 0: per epoch only.
step_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  every_n_train_steps: 1000
  enable_version_counter: false
  auto_insert_metric_name: false
