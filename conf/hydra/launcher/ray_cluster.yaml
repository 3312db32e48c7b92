# Hydra sweeps on a Ray cluster through hydra-ray-launcher (the ".[ray]" extra), one Ray task per job:
#   ray get-auth-token --generate                      # on the head: ~/.ray/auth_token; copy it to every node and client
#   RAY_AUTH_MODE=token ray start --head --port=6379   # on the head node; `ray start --address=HEAD:6379` on the others
#   RAY_AUTH_MODE=token python train.py -m hydra/launcher=ray_cluster hydra.launcher.ray.init.address=HEAD:6379 collector.workers=1 algo=ddpg,td3 seed=0,1,2
# Ray's token authentication: `ray start` runs without it where no token exists, so make one first; clients need
# RAY_AUTH_MODE=token and the token (~/.ray/auth_token or RAY_AUTH_TOKEN). Every node needs the same pharmapick
# install. Run directories are written on the node that runs the job, under
# hydra.sweep.dir: use a shared file system (or run the sweep from the head with a single node's paths).
# `hydra/launcher=ray` (the plugin's own config) starts a local Ray instead.
defaults:
  - ray

ray:
  init:
    address: auto
    object_store_memory: null  # the cluster's own (the launcher's default is refused when joining a cluster)
    runtime_env:
      env_vars:
        MUJOCO_GL: egl
  remote:
    # One job = the learner plus one in-process collection worker (pass collector.workers=1: the default, auto,
    # is one worker per core of the node); with collector.backend=ray its worker actors reserve
    # collector.ray_cpus_per_worker each on top.
    num_cpus: 1
