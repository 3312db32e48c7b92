# @package algo.noise
kind: ou
sigma: 0.2
ou_theta: 0.15
