# @package _global_
# Overfit a single batch (sanity check that the loss can go to ~0).
trainer:
  max_epochs: 50
  overfit_batches: 1
  check_val_every_n_epoch: 10
data:
  num_workers: 0
