"""kill -9 at any moment is survivable: a run killed ten times (during checkpoint writes, right after MCAP chunk
flushes, during evaluations and once at a fixed time) and re-run in the same directory each time ends complete and
consistent."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from train_helpers import ROOT, TINY

from pharmapick.recording import read_log
from pharmapick.training.checkpoint import load_checkpoint

TOTAL = 64
ARGS = [
    *[a for a in TINY if not a.startswith(("trainer.total_attempts", "trainer.checkpoint_every"))],
    f"trainer.total_attempts={TOTAL}",
    "trainer.checkpoint_every=8",
]


def _staging(run_dir: Path) -> bool:
    """A checkpoint save is under way (its staging files and temporary links are hidden entries)."""
    ck = run_dir / "checkpoints"
    return ck.is_dir() and any(p.name.startswith(".") for p in ck.iterdir())


def _mcap_sizes(run_dir: Path) -> tuple[int, ...]:
    return tuple(p.stat().st_size for p in sorted(run_dir.glob("episodes*.mcap")))


def _evaluating(run_dir: Path, done: set[int]) -> bool:
    """An evaluation is under way: the batch that triggers one (every 16 attempts) has just been logged."""
    paths = list(run_dir.glob("logs/**/scalars/time/attempts_per_s.csv"))
    if not paths:
        return False
    rows = paths[0].read_text().split()
    step = int(rows[-1].split(",")[0]) if rows else 0
    return step % 16 == 0 and step not in done


def _run_and_kill(run_dir: Path, moment: str, delay: float) -> bool:
    """Start train.py on run_dir and SIGKILL it at ``moment``; False when the run finished first."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, str(ROOT / "train.py"), *ARGS, f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    start, sizes = time.monotonic(), _mcap_sizes(run_dir)
    logged = list(run_dir.glob("logs/**/scalars/time/attempts_per_s.csv"))
    evaluated = {int(r.split(",")[0]) for r in logged[0].read_text().split()} if logged else set()
    try:
        while proc.poll() is None:
            now = time.monotonic() - start
            if moment == "checkpoint" and _staging(run_dir):
                break
            if moment == "evaluation" and _evaluating(run_dir, evaluated):
                time.sleep(0.02)  # inside the evaluation of 2 episodes that follows the batch's log
                break
            if moment == "mcap_flush" and _mcap_sizes(run_dir) != sizes and now > 1.0:
                break
            if moment == "time" and now >= delay:
                break
            time.sleep(0.0005)
        else:
            return False
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        return True
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_ten_kills_and_resumes_end_in_a_complete_consistent_run(tmp_path):
    run_dir = tmp_path / "run"
    moments = [("checkpoint", 0), ("mcap_flush", 0), ("evaluation", 0)] * 3 + [("time", 6.0)]
    killed = [m for m, d in moments if _run_and_kill(run_dir, m, d)]
    assert len(killed) >= 8, killed  # the run must not outpace the killer
    assert {"checkpoint", "mcap_flush", "evaluation"} <= set(killed)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, str(ROOT / "train.py"), *ARGS, f"hydra.run.dir={run_dir}"]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    state, meta, _ = load_checkpoint(run_dir)
    assert state["counters"]["attempts"] == TOTAL == meta["step"]
    # no staging files, temporary links or half-opened MCAP files left
    leftovers = [*(run_dir / "checkpoints").glob(".*"), *run_dir.glob(".episodes*"), *run_dir.rglob("*.tmp*")]
    assert not leftovers, leftovers
    logs = [read_log(p) for p in sorted(run_dir.glob("episodes*.mcap"))]  # each readable: its complete chunks
    assert len(logs) >= 2
    trained = {e.episode for log in logs for e in log.episodes if e.phase == "train"}
    assert trained == set(range(TOTAL)), sorted(set(range(TOTAL)) - trained)  # no attempt lost across the kills
    # The run directory read as one log: every attempt, evaluation episode and metrics step exactly once.
    run = read_log(run_dir)
    assert sorted(e.episode for e in run.episodes if e.phase == "train") == list(range(TOTAL))
    evals = sorted((e.step, e.episode) for e in run.episodes if e.phase == "eval")
    assert evals == [(s, i) for s in range(16, TOTAL + 1, 16) for i in range(2)]
    assert sorted(m["step"] for m in run.metrics) == list(range(16, TOTAL + 1, 16))
    for name, every in (("train/success_rate", 8), ("eval/success_rate", 16)):  # the CSV series, each step once
        (path,) = run_dir.glob(f"logs/**/scalars/{name}.csv")
        with open(path) as f:
            assert [int(float(r[0])) for r in csv.reader(f)] == list(range(every, TOTAL + 1, every)), name
