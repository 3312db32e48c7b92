# @package algo.noise
kind: null  # the algorithm's default: ddpg/td3 gaussian, self_ddpg adaptive_param, sac none
