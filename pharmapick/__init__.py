"""pharmapick: TorchRL training framework for suction-picking robots in automated pharmacies."""

__version__ = "0.1.0"
