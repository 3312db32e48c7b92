# A generated pharmacy stock (pharmapick/sim/stock.py): 2,000 SKUs from the pack archetypes, each with label art, a
# GTIN and 1-4 lots (batch, expiry), fixed by seed. split=train (80%) for training, heldout (20%) for evaluation only.
#   python train.py catalogue=generated env=tote ;  python -m pharmapick.catalogue show catalogue=generated
source: generated
n_skus: 2000
seed: 0
split: train
heldout_fraction: 0.2
today: "2026-12-18"
expired_fraction: 0.05
