"""Tiny training runs for the tests: in-process through :func:`pharmapick.training.loop.train` (what train.py's
Hydra job calls), and as the ``python train.py`` command for the few tests of the command line itself."""

import os
import subprocess
import sys
from pathlib import Path

from pharmapick.training.config import compose_config
from pharmapick.training.loop import TrainResult, train

ROOT = Path(__file__).resolve().parents[2]

# A real but tiny run: every stage (collector, replay, update, eval, checkpoint, MCAP) executes.
TINY = [
    "trainer.total_attempts=32",
    "trainer.attempts_per_batch=8",
    "trainer.warmup_attempts=8",
    "trainer.batch_size=8",
    "trainer.updates_per_batch=1",
    "trainer.eval_every=16",
    "trainer.eval_episodes=2",
    "trainer.checkpoint_every=16",
    "trainer.progress=false",
    "perception.crop_size=32",
    "buffer.capacity=256",
    "recording.mode=all",
    # The default randomization, told the true camera: no calibration per cell (~0.35 s per env and evaluation
    # cell). The calibration's own tests are tests/sim/test_randomization.py and tests/analysis/test_robustness.py.
    "env.randomization.calibration=truth",
    # One in-process worker (the default, auto, is one per core): the tests that need worker processes say so.
    "collector.workers=1",
]


def with_override(args: list[str], override: str) -> list[str]:
    """``args`` with ``override`` (key=value) in place of any override of the same key."""
    key = override.split("=", 1)[0]
    return [a for a in args if a.split("=", 1)[0] != key] + [override]


def train_in_process(run_dir: Path, args: list[str]) -> TrainResult:
    """Compose conf/ with ``args`` as train.py does and train into ``run_dir`` in this process (train validates)."""
    return train(compose_config(args, ROOT / "conf"), run_dir, overrides=list(args))


def run_cli(args, check=True, timeout=600):
    """Run ``python train.py`` in a subprocess (as users do) and return the CompletedProcess."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("HYDRA_FULL_ERROR", None)  # the one-line errors are part of the command line's contract
    proc = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"train.py {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return proc
