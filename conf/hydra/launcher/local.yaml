# A sweep (mixdepth-train -m ...) as local subprocesses through submitit (pip install mixdepth[cluster]): the same
# code path as hydra/launcher=slurm, without a cluster (e.g. to try a sweep before submitting it).
defaults:
  - submitit_local

timeout_min: 60
cpus_per_task: 1
gpus_per_node: 0
nodes: 1
tasks_per_node: 1
