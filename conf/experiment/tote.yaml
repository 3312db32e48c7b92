# @package _global_
# The documented tote training: dense totes of the generated catalogue's training SKUs (24 packs of 8 SKUs, up to 3
# deep, GS1 codes, FEFO), picked down in work orders of 12 requests (env.scene.order_size), the image-only pipeline
# on a randomized cell. 4,000 attempts: ~6-8 min on this 2-core CPU (337-397 s, 2026-12-24; 493-498 s with tests beside it).
# Evaluate on held-out SKUs and sensing (docs/stock.md section 2b):
#   python -m pharmapick.evaluate checkpoint=RUN env=tote catalogue=generated catalogue.split=heldout \
#       randomization=shifted episodes=400 workers=2
defaults:
  - override /env: tote
  - override /catalogue: generated
  - override /detector: learned
  - override /randomization: standard
catalogue:
  split: train
trainer:
  total_attempts: 4000
  eval_every: 512
  eval_episodes: 48
