# @package _global_
# The paper's protocol: 20,000 grasp attempts per algorithm on multi_drug, same networks for all four.
# Sweep: python train.py -m experiment=paper algo=ddpg,td3,sac,self_ddpg seed=0,1,2
defaults:
  - override /env: multi_drug
trainer:
  total_attempts: 20000
  eval_every: 1000
  eval_episodes: 100
  checkpoint_every: 2000
recording:
  mode: every_n
  every: 50
