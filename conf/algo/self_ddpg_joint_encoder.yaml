# Ablation: self_ddpg without its shared-encoder rule (the actor loss reaches the shared encoder too, as in plain
# DDPG with one encoder); the adaptive parameter-space noise is kept. Compared with self_ddpg in docs/benchmark.md.
defaults:
  - /schema/algo/self_ddpg@_here_
  - _self_
variant: joint_encoder
actor_encoder_grad: true
