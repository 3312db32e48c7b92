# self_ddpg: see AlgoConfig in pharmapick/training/config.py for every field.
name: self_ddpg
# The paper's method: DDPG + candidate-region constraint + shared encoder (trained by the TD loss) + adaptive
# parameter-space noise (noise=default resolves to adaptive_param for this algorithm).
