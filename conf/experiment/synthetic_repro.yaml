# @package _global_
# Synthetic-scale reproduction (make reproduce-synthetic): every run shares encoder, decoder, resolution, steps
# and seed; the driver (mixdepth.cli.reproduce) sets model / mode / variance per run.
defaults:
  - override /encoder: convnext_atto
  - override /decoder: md2

data:
  # 64x320 keeps the nine runs (M and S pairs, three ablation variants, the warm M pair) inside 60 min on two
  # CPU cores while keeping the 320-pixel width, i.e. the stereo disparities in pixels, of the CPU preset.
  height: 64
  width: 320
  batch_size: 4
  num_workers: 1
  # 320 samples / batch 4 = 80 steps per epoch, 400 steps in all.
  train_samples: 320
  val_samples: 16
  test_samples: 64

optimizer:
  lr: 2.0e-4

scheduler:
  step_size: 4

trainer:
  max_epochs: 5
  log_every_n_steps: 10
