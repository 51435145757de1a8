# @package _global_
# A few batches per epoch, two epochs: a quick end-to-end check with real logs and checkpoints.
trainer:
  max_epochs: 2
  limit_train_batches: 3
  limit_val_batches: 1
  limit_test_batches: 1
  log_every_n_steps: 1
data:
  num_workers: 0
  train_samples: 16
  val_samples: 4
  test_samples: 4
