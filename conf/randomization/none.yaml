# @package env.randomization
# The clean cell: fixed lights and materials, perfect RGB-D, the camera pose handed to perception. Bit-identical to
# the cell before randomization existed (the paper's reproduction keeps it). Every field's meaning and allowed range:
# pharmapick/sim/randomization.py (RandomizationConfig).
name: none
calibration: truth
