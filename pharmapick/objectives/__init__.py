"""Value-estimation pieces extending TorchRL objectives (the terminal TD(0) shortcut, the fused soft update)."""

from pharmapick.objectives.value import FusedSoftUpdate, TerminalTD0Estimator, use_terminal_td0

__all__ = ["FusedSoftUpdate", "TerminalTD0Estimator", "use_terminal_td0"]
