"""The pharmacy pick task for Gymnasium users (Stable-Baselines3, CleanRL, own code): the TorchRL env stack train.py
builds, behind ``gymnasium.Env``. The ids are registered by ``import pharmapick`` (:data:`pharmapick.ENV_IDS`); the
envs are in :mod:`pharmapick.gym.env` (imported only when an env is made)."""

from pharmapick import ENV_IDS, register_envs

__all__ = ["ENV_IDS", "register_envs"]
