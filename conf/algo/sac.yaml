# sac: see AlgoConfig in pharmapick/training/config.py for every field.
name: sac
