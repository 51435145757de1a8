# One CPU process (the full list of settable Trainer arguments is in base.yaml).
defaults:
  - base
  - _self_
accelerator: cpu
devices: 1
max_epochs: 30
precision: 32-true
log_every_n_steps: 10
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
deterministic: false
