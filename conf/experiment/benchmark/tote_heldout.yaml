# @package _global_
# Benchmark tier "tote_heldout": dense totes (24 packs of 8 SKUs, stacked up to 3 deep) of the generated catalogue,
# trained on its training SKUs and evaluated on the 400 held-out SKUs never seen; identity and expiry from each
# pack's GS1 DataMatrix, FEFO, the image-only pipeline on a randomized cell; each tote is picked down in work orders
# of 12 requests (env=tote's order_size, 3 motions each) with the tote's bellows cup. The documented tote training
# length (4,000 attempts), then 504 fresh attempts (14 work orders set up on seeds from 7,400,000, ~420
# requests) on the held-out SKUs under shifted sensing, reported per request (fulfilled within 3 motions) and per
# attempt. ~8-10 min a run on this 2-core CPU (docs/stock.md section 2).
defaults:
  - override /env: tote
  - override /catalogue: generated
  - override /detector: learned
  - override /randomization: standard
catalogue:
  split: train
benchmark:
  tier: tote_heldout
  fresh_episodes: 504
  fresh_seed: 7400000
  fresh_split: heldout
  fresh_randomization: shifted
  threshold: 0.5
trainer:
  total_attempts: 4000
  eval_every: 512
  eval_episodes: 48
  checkpoint_every: 0
collector:
  workers: 1
recording:
  mode: every_n
  every: 100
