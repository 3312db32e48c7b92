"""pharmapick: TorchRL training framework for suction-picking robots in automated pharmacies."""

import logging
import os

# Headless rendering through EGL unless the user chose another backend (robosuite forces egl too).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

__version__ = "0.1.0"

# robosuite logs these benign notices on every import/reset (no private macro file, optional robosuite_models
# and mink IK, controller parts our robots do not have); drop exactly those, keep everything else.
_BENIGN = (
    "private macro file",
    "setup_macros.py",
    "robosuite_models",
    "mink-based whole-body IK",
    "Loading controller configuration",
    "but the robot does not have this component",
)


class _BenignRobosuiteNotices(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        return not any(s in msg for s in _BENIGN)


logging.getLogger("robosuite_logs").addFilter(_BenignRobosuiteNotices())

# gymnasium.make("pharmapick/PharmacyPick-v0") after `import pharmapick` (string entry points: nothing heavy loads).
from pharmapick.gym.registration import register_envs  # noqa: E402

register_envs()
