# One GPU per SLURM task with Lightning's SLURM environment: auto_requeue saves hpc_ckpt_N.ckpt in the run directory
# and requeues the job on SIGUSR1 (sbatch --signal=USR1@120); a requeued job resumes by itself (docs/reliability.md).
# For several GPUs per job set devices / num_nodes and strategy=ddp (with use_distributed_sampler=false, as ddp).
defaults:
  - gpu
  - _self_
use_distributed_sampler: false
plugins:
  - _target_: lightning.pytorch.plugins.environments.SLURMEnvironment
    auto_requeue: true
