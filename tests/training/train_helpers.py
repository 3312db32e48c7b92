import os
import subprocess
import sys
from pathlib import Path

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
]


def run_train(args, check=True, timeout=600):
    """Run train.py in a subprocess (as users do) and return the CompletedProcess."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HYDRA_FULL_ERROR": "1"}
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
