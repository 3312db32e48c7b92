# self_ddpg: the fields are self_ddpg's config dataclass in pharmapick/agents/algos/self_ddpg.py.
# The paper's method: DDPG + candidate-region constraint + shared encoder (trained by the TD loss) + adaptive
# parameter-space noise (noise=default resolves to adaptive_param for this algorithm).
defaults:
  - /schema/algo/self_ddpg@_here_
  - _self_
