# Tuned: self_ddpg acting with its online networks at inference instead of their Polyak averages (tau 0.005). On
# the benchmark's short budgets the averages lag far behind (500 attempts are ~85 updates: training success 0.8-0.9
# with the noisy online actor against 0.4-0.5 evaluated with the averages, docs/benchmark.md); both of its parts
# (adaptive parameter noise, the shared-encoder rule) are kept.
defaults:
  - /schema/algo/self_ddpg@_here_
  - _self_
variant: tuned
eval_networks: online
