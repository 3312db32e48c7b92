"""kill -9 at any moment is survivable: a run on coded stock killed six times (during a checkpoint write, right after
an MCAP chunk flush, during an evaluation, during the update that follows an audit append, during collection, and
at a fixed time) and re-run in the same directory each time ends as the run that was never stopped: the same
weights, series and audit, every attempt and record once, nothing torn."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from train_helpers import ROOT, TINY, train_in_process

from pharmapick.recording import read_log
from pharmapick.training.checkpoint import load_checkpoint

TOTAL = 64
ARGS = [
    *[a for a in TINY if not a.startswith(("trainer.total_attempts", "trainer.checkpoint_every"))],
    f"trainer.total_attempts={TOTAL}",
    "trainer.checkpoint_every=8",
    # coded stock: every dispensed pack's serial goes into audit.jsonl (two packs of one SKU, the oracle detector)
    *["catalogue=generated", "env=identical_pair", "detector=oracle"],
]


def _staging(run_dir: Path) -> bool:
    """A checkpoint save is under way (its staging files and temporary links are hidden entries)."""
    ck = run_dir / "checkpoints"
    return ck.is_dir() and any(p.name.startswith(".") for p in ck.iterdir())


def _mcap_sizes(run_dir: Path) -> tuple[int, ...]:
    return tuple(p.stat().st_size for p in sorted(run_dir.glob("episodes*.mcap")))


def _logged(run_dir: Path) -> set[int]:
    """The steps of the batches logged so far (time/attempts_per_s is logged once per batch)."""
    paths = list(run_dir.glob("logs/**/scalars/time/attempts_per_s.csv"))
    return {int(r.split(",")[0]) for r in paths[0].read_text().split()} if paths else set()


def _audit_size(run_dir: Path) -> int:
    path = run_dir / "audit.jsonl"
    return path.stat().st_size if path.exists() else 0


def _evaluating(run_dir: Path, done: set[int]) -> bool:
    """An evaluation is under way: the batch that triggers one (every 16 attempts) has just been logged."""
    step = max(_logged(run_dir), default=0)
    return step > 0 and step % 16 == 0 and step not in done


def _run_and_kill(run_dir: Path, moment: str, delay: float) -> bool:
    """Start train.py on run_dir and SIGKILL it at ``moment``; False when the run finished first."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, str(ROOT / "train.py"), *ARGS, f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    start, sizes, audited = time.monotonic(), _mcap_sizes(run_dir), _audit_size(run_dir)
    evaluated = _logged(run_dir)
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
            if moment == "update" and _audit_size(run_dir) != audited:
                time.sleep(0.01)  # a batch's audit is appended as it is counted, then the updates on it run
                break
            if moment == "collection" and _logged(run_dir) - evaluated:
                time.sleep(0.05)  # a batch past the last run's was logged: the next one is being collected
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


def _csv(run_dir: Path, name: str) -> list[list[str]]:
    (path,) = run_dir.glob(f"logs/**/scalars/{name}.csv")
    with open(path) as f:
        return list(csv.reader(f))


@pytest.mark.slow
def test_six_kills_and_resumes_end_as_the_run_never_stopped(tmp_path):
    run_dir, straight = tmp_path / "run", tmp_path / "straight"
    moments = ["checkpoint", "mcap_flush", "evaluation", "update", "collection", "time"]
    killed = [m for m in moments if _run_and_kill(run_dir, m, 9.0)]
    assert killed == moments, killed  # the run must not outpace the killer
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
    # ... and it is the run that was never stopped: the same weights, series, attempts and audit
    train_in_process(straight, ARGS)
    ref, _, _ = load_checkpoint(straight)
    for k, v in ref["agent"]["loss"].items():
        if torch.is_tensor(v):
            assert torch.equal(v, state["agent"]["loss"][k]), k
    for name in ("train/success_rate", "train/sigma", "eval/success_rate"):
        assert _csv(run_dir, name) == _csv(straight, name), name
    outcomes = [
        sorted((e.episode, e.outcome["reason"]) for e in read_log(d).episodes if e.phase == "train")
        for d in (run_dir, straight)
    ]
    assert outcomes[0] == outcomes[1]
    audit = (run_dir / "audit.jsonl").read_text()
    assert audit.endswith("\n") and audit == (straight / "audit.jsonl").read_text()  # no torn or repeated record
    records = [json.loads(line) for line in audit.splitlines()]
    assert records and len({r["serial"] for r in records}) == len(records)  # no serial dispensed twice
