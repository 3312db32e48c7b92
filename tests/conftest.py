"""Shared test setup: headless rendering, small thread pools (CI has 2 cores), and tiny training runs shared by
the tests that only read a run's outputs."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

import pharmapick  # noqa: E402,F401  (before robosuite: filters its benign notices)

sys.path.insert(0, str(Path(__file__).resolve().parent / "training"))
from train_helpers import TINY, train_in_process  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture
def tiny():
    """The tiny run's overrides (a fresh list a test may change)."""
    return list(TINY)


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory) -> Path:
    """One tiny self_ddpg run (32 attempts, evaluations at 16 and 32, every episode recorded), trained once per
    session in-process. Read it, never write into it: copy it first (``shutil.copytree``)."""
    run_dir = tmp_path_factory.mktemp("tiny_run") / "self_ddpg"
    train_in_process(run_dir, TINY)
    return run_dir
