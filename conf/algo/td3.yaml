# td3: see AlgoConfig in pharmapick/training/config.py for every field.
name: td3
