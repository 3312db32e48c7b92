# @package algo.noise
# Ornstein-Uhlenbeck action noise; sigma, ou_theta: NoiseConfig's (pharmapick/exploration/noise.py).
kind: ou
