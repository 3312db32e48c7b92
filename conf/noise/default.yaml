# @package algo.noise
# The algorithm's default: ddpg/td3 gaussian, self_ddpg adaptive_param, sac none (NoiseConfig.kind null, resolved by
# the algorithm), unless the algorithm's own YAML names a kind (conf/algo/self_ddpg_gaussian.yaml). This file sets
# nothing, so an algo YAML's noise survives it; noise=<kind> on the command line always wins.
{}
