"""pharmapick: TorchRL training framework for suction-picking robots in automated pharmacies.

Importing the package sets up headless rendering, quiets robosuite's benign notices and registers the Gymnasium
ids (:data:`ENV_IDS`): ``import pharmapick; gymnasium.make("pharmapick/PharmacyPick-v0")``, or without the import
``gymnasium.make("pharmapick:pharmapick/PharmacyPick-v0")`` (gymnasium imports the module before the ``:``).
Gymnasium 1.x loads no plugin entry points, so the package's own import is where its ids are registered. Entry
points are strings, so registering imports neither torch nor the simulator; the envs are :mod:`pharmapick.gym.env`'s.
"""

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

import gymnasium  # noqa: E402  (after MUJOCO_GL is set: nothing it loads may pick a GL backend first)

#: Gymnasium id -> entry point (``module:class``).
ENV_IDS: dict[str, str] = {
    "pharmapick/PharmacyPick-v0": "pharmapick.gym.env:PharmacyPickGymEnv",
    "pharmapick/PharmacyPickCandidates-v0": "pharmapick.gym.env:PharmacyPickCandidatesGymEnv",
}


def register_envs() -> None:
    """Register every id once (re-importing the package does not re-register, so gymnasium does not warn)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


register_envs()
