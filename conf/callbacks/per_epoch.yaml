# The default callbacks plus one checkpoint per epoch, all kept (checkpoints/epoch0.ckpt, epoch1.ckpt, ...): for
# readings across epochs such as experiments/target_consistency.py. `callbacks=per_epoch`.
defaults:
  - default
  - _self_

epoch_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: epoch{epoch}
  # With save_top_k=-1 every epoch is kept whatever the score; the monitor and mode only give this callback a state
  # key of its own (Lightning keys a ModelCheckpoint's state by them, and last_checkpoint has no monitor).
  save_top_k: -1
  monitor: val/AbsRel
  mode: max
  auto_insert_metric_name: false
