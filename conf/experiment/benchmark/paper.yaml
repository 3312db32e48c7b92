# @package _global_
# Benchmark tier "paper": the paper's cell (multi_drug, the 10 drugs, clean sensing with the camera pose handed over,
# the oracle detector standing in for its YOLOv3) and the paper's plain RGB-D crops (no box-context channels) for
# every algorithm: the one setting of this cell with headroom (docs/results.md 3b: self_ddpg_paper 0.87 after
# 20,000 attempts). Fixed protocol: 3,000 attempts, one collection worker per run (the streams do not depend on the
# machine), a periodic evaluation every 500 attempts (after 512, 1,024, ..., 3,008: whole batches of 16) on the same 50 scenes for every run, then 400 fresh scenes
# from 7,100,000. Run: python -m pharmapick.benchmark run paper --algos ddpg,td3,sac,self_ddpg --seeds 5
defaults:
  - override /env: multi_drug
  - override /catalogue: paper
  - override /detector: oracle
  - override /randomization: none
benchmark:
  tier: paper
  fresh_episodes: 400
  fresh_seed: 7100000
  threshold: 0.8
perception:
  box_channels: false
trainer:
  total_attempts: 3000
  eval_every: 500
  eval_episodes: 50
  checkpoint_every: 0
collector:
  workers: 1
recording:
  mode: every_n
  every: 100
