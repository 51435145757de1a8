# A sweep (mixdepth-train -m ...) as SLURM jobs through Hydra's submitit launcher (pip install mixdepth[cluster]):
#   mixdepth-train -m hydra/launcher=slurm trainer=slurm hydra.launcher.partition=gpu seed=1,2,3
# A job pre-empted or at its time limit gets submitit's signal (signal_delay_s before the end), is requeued, and the
# requeued job resumes from its own checkpoints/last.ckpt (written every callbacks.step_checkpoint steps); see
# docs/reliability.md. Every field of the plugin can be set here or on the command line (hydra.launcher.X=...).
defaults:
  - submitit_slurm

timeout_min: 4320
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 64
partition: null
account: null
qos: null
signal_delay_s: 120
max_num_timeout: 10
array_parallelism: 64
