# @package algo.noise
# Plappert et al. 2017 / the paper's Eq. 10-12.
kind: adaptive_param
param_sigma_init: 0.05
param_target_std: 0.2
param_alpha: 1.01
