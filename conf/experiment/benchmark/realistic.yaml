# @package _global_
# Benchmark tier "realistic": the image-only pipeline on a randomized cell (light, materials, camera, RGB-D noise;
# the camera pose estimated by calibration), the learned detector, touching packs (env=clutter), the paper's 10
# drugs. 2,000 attempts (the default run's length), then 400 fresh scenes from 7,300,000. About 2-3x the CPU per
# attempt of the paper tier (clutter's physics, rendering, the detector, each cell's calibration).
defaults:
  - override /env: clutter
  - override /catalogue: paper
  - override /detector: learned
  - override /randomization: standard
benchmark:
  tier: realistic
  fresh_episodes: 400
  fresh_seed: 7300000
  threshold: 0.9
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
