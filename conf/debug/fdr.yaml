# @package _global_
# One batch of train/val/test, no checkpoints or logs (Lightning fast_dev_run).
trainer:
  fast_dev_run: true
data:
  num_workers: 0
