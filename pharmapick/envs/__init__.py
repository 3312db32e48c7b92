"""TorchRL environments over the PharmacyPick simulation."""

from pharmapick.envs.pick_env import PharmacyPickEnv, make_env

__all__ = ["PharmacyPickEnv", "make_env"]
