"""Loss modules extending TorchRL objectives."""

from pharmapick.objectives.self_ddpg import SelfDDPGLoss

__all__ = ["SelfDDPGLoss"]
