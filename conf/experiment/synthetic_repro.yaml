# @package _global_
# Synthetic-scale reproduction (make reproduce-synthetic): every run shares encoder, decoder, resolution, steps
# and seed; the driver (mixdepth.cli.reproduce) sets model / mode / variance per run.
defaults:
  - override /encoder: convnext_atto
  - override /decoder: md2

data:
  height: 96
  width: 320
  batch_size: 4
  num_workers: 1
  train_samples: 400
  val_samples: 16
  test_samples: 64

optimizer:
  lr: 2.0e-4

scheduler:
  step_size: 4

trainer:
  max_epochs: 5
  log_every_n_steps: 10
