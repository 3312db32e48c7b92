# @package algo.noise
kind: none
