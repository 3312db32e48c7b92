"""Shared test setup: headless rendering and small thread pools (CI has 2 cores)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import torch  # noqa: E402

import pharmapick  # noqa: E402,F401  (before robosuite: filters its benign notices)

torch.set_num_threads(1)
