# @package _global_
# Benchmark tier "tote_heldout": dense totes (24 packs of 8 SKUs, stacked up to 3 deep) of the generated catalogue,
# trained on its training SKUs and evaluated on the 400 held-out SKUs never seen; identity and expiry from each
# pack's GS1 DataMatrix, FEFO, the image-only pipeline on a randomized cell; each tote is picked down in work orders
# of 12 requests (env=tote's order_size). 2,000 attempts, then 400 fresh requests (orders set up on seeds from
# 7,400,000) drawn from the held-out split. ~5-7 attempts/s on one core since work orders (docs/stock.md 2b).
defaults:
  - override /env: tote
  - override /catalogue: generated
  - override /detector: learned
  - override /randomization: standard
catalogue:
  split: train
benchmark:
  tier: tote_heldout
  fresh_episodes: 400
  fresh_seed: 7400000
  fresh_split: heldout
  threshold: 0.5
trainer:
  total_attempts: 2000
  eval_every: 500
  eval_episodes: 50
  checkpoint_every: 0
collector:
  workers: 1
recording:
  mode: every_n
  every: 100
