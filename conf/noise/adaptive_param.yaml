# @package algo.noise
# Plappert et al. 2017 / the paper's Eq. 10-12; every value is NoiseConfig's (pharmapick/exploration/noise.py).
kind: adaptive_param
