# @package algo.noise
kind: gaussian
sigma: 0.2
sigma_end: 0.2
