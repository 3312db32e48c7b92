# @package _global_
# self_ddpg exactly as the paper poses it: the candidate crop is the plain RGB-D image (no box-context channels,
# which the tuned default adds for every algorithm; see perception.box_channels in envs/stack.py), and the
# trained (online) networks act at inference (the tuned default acts with their Polyak averages). Compared
# against the tuned self_ddpg in docs/results.md.
defaults:
  - /schema/algo/self_ddpg@algo
  - _self_
algo:
  variant: paper
  eval_networks: online
perception:
  box_channels: false
