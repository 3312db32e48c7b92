# ddpg: the fields are ddpg's config dataclass in pharmapick/agents/algos/ddpg.py.
defaults:
  - /schema/algo/ddpg@_here_
  - _self_
