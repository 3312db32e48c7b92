# Tuned: self_ddpg acting with its online networks at inference instead of their Polyak averages (tau 0.005). It
# trains exactly as self_ddpg does; on the benchmark's short budgets the averages lag far behind (small_packs, 512
# attempts, ~85 updates: the same weights score 0.94-0.98 on the periodic scenes acting online, 0.36-0.72 with the
# averages; docs/results.md section 10). Both of its parts (adaptive parameter noise, the encoder rule) are kept.
defaults:
  - /schema/algo/self_ddpg@_here_
  - _self_
variant: tuned
eval_networks: online
