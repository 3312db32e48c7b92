# SLURM through hydra-submitit-launcher: python train.py -m hydra/launcher=slurm hydra.launcher.partition=cpu ...
# (tested here with submitit's local executor: hydra/launcher=submitit_local)
defaults:
  - submitit_slurm

partition: null
timeout_min: 120
cpus_per_task: 2
mem_gb: 8
tasks_per_node: 1
nodes: 1
array_parallelism: 64
setup:
  - export MUJOCO_GL=egl
