# @package algo.noise
# Additive Gaussian action noise; sigma, sigma_end: NoiseConfig's (pharmapick/exploration/noise.py).
kind: gaussian
