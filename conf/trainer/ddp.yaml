# Multi-GPU data parallel (single run; for multirun sweeps on a cluster use the submitit launcher).
defaults:
  - gpu
accelerator: gpu
devices: -1
strategy: ddp
sync_batchnorm: true
# The data module splits every global batch and the validation set between the ranks itself
# (mixdepth.data.sampling), so that resume is exact and no validation image counts twice.
use_distributed_sampler: false
