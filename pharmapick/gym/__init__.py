"""The pharmacy pick task for Gymnasium users (Stable-Baselines3, CleanRL, own code): the TorchRL env stack train.py
builds, behind ``gymnasium.Env``. The ids are in :mod:`pharmapick.gym.registration`; the envs in
:mod:`pharmapick.gym.env` (imported only when an env is made)."""

from pharmapick.gym.registration import ENV_IDS, register_envs

__all__ = ["ENV_IDS", "register_envs"]
