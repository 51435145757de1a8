# One GPU (the full list of settable Trainer arguments is in base.yaml).
defaults:
  - base
  - _self_
accelerator: gpu
devices: 1
max_epochs: 30
# 16-mixed for speed; the warping grid stays float32 inside mixdepth.core.propagation.
precision: 32-true
log_every_n_steps: 50
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
# grid_sample's CUDA backward has no deterministic kernel: "warn" instead of raising.
deterministic: warn
