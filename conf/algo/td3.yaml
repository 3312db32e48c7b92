# td3: the fields are td3's config dataclass in pharmapick/agents/algos/td3.py.
defaults:
  - /schema/algo/td3@_here_
  - _self_
