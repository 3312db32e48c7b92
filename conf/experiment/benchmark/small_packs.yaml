# @package _global_
# Benchmark tier "small_packs", made hard for exploration: the four smallest packs of the catalogue (eye drops
# 50 x 30 mm, atorvastatin, vitamin D3, omeprazole), which lift only when the cup lands within +-5 mm of the top
# face's centre across the pack (eye drops; ../shared/diagnostics/offset_tolerance.py), on a budget of 500 attempts
# (160 of them random warm-up). Measured, the reward is less sparse than designed: random grasps succeed in ~36% of
# attempts (the warm-up's success); what is measured is how fast exploration turns them into a grasp on the centre.
# Every algorithm tried reaches 1.00 by 1,500 attempts (measured), so the budget is where they differ. Clean
# sensing and the oracle detector, the tuned input (box context) for every algorithm: exploration, not perception. A periodic evaluation once 100 attempts have passed since the last; with batches of 16 that is after 112, 224, 336 and 448 attempts, and at the end, after 512 (the collector trains whole batches: `benchmark tiers` prints the schedule). Then 400 fresh scenes from 7,200,000.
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
  total_attempts: 500
  eval_every: 100
  eval_episodes: 50
  checkpoint_every: 0
collector:
  workers: 1
recording:
  mode: every_n
  every: 100
