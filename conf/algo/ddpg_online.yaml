# Control: ddpg acting with its online networks at inference (as self_ddpg_tuned does), to tell what the tuning
# buys self_ddpg from what it buys any DDPG (docs/benchmark.md).
defaults:
  - /schema/algo/ddpg@_here_
  - _self_
variant: online
eval_networks: online
