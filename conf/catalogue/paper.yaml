# The paper's 10 hand-written drugs (pharmapick/sim/catalogue.py); no GS1 codes are printed on them.
source: paper
