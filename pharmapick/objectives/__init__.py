"""Loss modules extending TorchRL objectives."""

from pharmapick.objectives.self_ddpg import SelfDDPGLoss
from pharmapick.objectives.value import FusedSoftUpdate, TerminalTD0Estimator, use_terminal_td0

__all__ = ["FusedSoftUpdate", "SelfDDPGLoss", "TerminalTD0Estimator", "use_terminal_td0"]
