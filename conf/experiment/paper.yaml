# @package _global_
# The paper's protocol: 20,000 grasp attempts per algorithm on multi_drug, same networks for all four, on the clean
# cell with the oracle detector (as every result in docs/results.md before 2026-12-18 was run).
# Sweep: python train.py -m experiment=paper algo=ddpg,td3,sac,self_ddpg seed=0,1,2
defaults:
  - override /env: multi_drug
  - override /detector: oracle         # the paper's YOLOv3 stands in as the oracle's error model
  - override /randomization: none      # the paper's clean cell, the camera pose handed over
trainer:
  total_attempts: 20000
  eval_every: 1000
  eval_episodes: 100
  checkpoint_every: 2000
collector:
  workers: 1  # as those results were run (the default, auto, is one worker per core: other streams per run)
recording:
  mode: every_n
  every: 50
