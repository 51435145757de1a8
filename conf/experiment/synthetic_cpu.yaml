# @package _global_
# Small CPU preset (the default of `make train`): trains the mixture model in stereo mode on the built-in
# synthetic scenes at 96x320 with a tiny ConvNeXt, then evaluates on the synthetic test split.
defaults:
  - override /encoder: convnext_atto
  - override /mode: S

data:
  height: 96
  width: 320
  batch_size: 4
  num_workers: 1
  train_samples: 400
  val_samples: 16
  test_samples: 32

optimizer:
  lr: 2.0e-4

scheduler:
  step_size: 4

trainer:
  max_epochs: 5
  log_every_n_steps: 10
