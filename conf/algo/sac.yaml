# sac: the fields are sac's config dataclass in pharmapick/agents/algos/sac.py.
defaults:
  - /schema/algo/sac@_here_
  - _self_
