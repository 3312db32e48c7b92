# @package _global_
# Benchmark tier "small_packs", made hard for exploration: the four smallest packs of the catalogue (eye drops
# 50 x 30 mm, atorvastatin, vitamin D3, omeprazole), which lift only when the cup lands within +-5 mm of the top
# face's centre across the pack (eye drops; ../shared/diagnostics/offset_tolerance.py), on a budget of 1,500
# attempts: a random suction point rarely succeeds, so the reward is sparse until the policy has found the centre.
# Clean sensing and the oracle detector, the tuned input (box context) for every algorithm: what is tested is
# exploration, not perception. 400 fresh scenes from 7,200,000.
defaults:
  - override /env: small_packs
  - override /catalogue: paper
  - override /detector: oracle
  - override /randomization: none
benchmark:
  tier: small_packs
  fresh_episodes: 400
  fresh_seed: 7200000
  threshold: 0.9
trainer:
  total_attempts: 1500
  eval_every: 250
  eval_episodes: 50
  checkpoint_every: 0
collector:
  workers: 1
recording:
  mode: every_n
  every: 100
