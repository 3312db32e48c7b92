"""pharmapick: TorchRL training framework for suction-picking robots in automated pharmacies."""

import os

# Headless rendering through EGL unless the user chose another backend (robosuite forces egl too).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

__version__ = "0.1.0"
