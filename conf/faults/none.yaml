# @package env.faults
# No faults: the cell of before, bit for bit (nothing is drawn). Every field's meaning and allowed range:
# pharmapick/sim/faults.py (FaultsConfig).
name: none
