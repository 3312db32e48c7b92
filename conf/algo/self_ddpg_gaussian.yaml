# Ablation: self_ddpg without its adaptive parameter-space noise (Gaussian action noise instead, as ddpg explores);
# the shared-encoder rule is kept. The benchmark's paper tier compares it with self_ddpg (docs/benchmark.md).
defaults:
  - /schema/algo/self_ddpg@_here_
  - _self_
variant: gaussian
noise:
  kind: gaussian
