# redq: the fields are redq's config dataclass in pharmapick/agents/algos/redq.py.
defaults:
  - /schema/algo/redq@_here_
  - _self_
