# Multi-GPU data parallel (single run; for multirun sweeps on a cluster use the submitit launcher).
defaults:
  - gpu
accelerator: gpu
devices: -1
strategy: ddp
sync_batchnorm: true
use_distributed_sampler: true
