"""Disk benchmark: what one training run leaves on disk, measured on a short run and projected to a long one.

``python -m pharmapick.bench disk [--attempts 1000] [--target 20000] [overrides] --json`` runs ``train.py`` (the
default config plus the overrides) for ``--attempts`` attempts, measures its run directory by part, and projects
each part to ``--target`` attempts with the same settings, showing the arithmetic:

* checkpoints: ``keep`` step checkpoints + the best (agent, optimisers, counters, one file each) + one replay
  buffer (``last``'s): ``(keep + 1) x agent_bytes + min(capacity, attempts) x bytes_per_row``;
* ``episodes.mcap``: bytes per recorded episode x (training episodes / ``recording.every`` + evaluations x
  ``eval_episodes``);
* ``logs/``: bytes per logged batch x attempts / ``attempts_per_batch``;
* the rest (configs, provenance): as measured.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from pharmapick.bench import stage
from pharmapick.resources import repository_root

ROOT = repository_root()
BUDGET_BYTES = 10**9
"""The reliability issue's budget for a 20,000-attempt run with the default settings."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the disk benchmark's options."""
    parser.add_argument("--attempts", type=int, default=1000, help="attempts of the measured run (default 1000)")
    parser.add_argument("--target", type=int, default=20_000, help="attempts to project to (default 20000)")
    parser.add_argument("overrides", nargs="*", help="train.py overrides, e.g. recording.every=50")


def check(args: argparse.Namespace) -> str | None:
    """Positive counts, a checkout to run train.py from, and overrides train.py accepts (its own check)."""
    from pharmapick.resources import config_dir
    from pharmapick.training.command_line import check_overrides

    for name in ("attempts", "target"):
        if getattr(args, name) < 1:
            return f"--{name} {getattr(args, name)}: must be >= 1"
    if ROOT is None or not (ROOT / "train.py").is_file():
        return "the disk benchmark runs train.py from a repository checkout"
    return check_overrides([f"trainer.total_attempts={args.attempts}", *args.overrides], config_dir())


def _bytes(path: Path) -> int:
    if path.is_symlink() or not path.exists():
        return 0
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def _evaluations(trainer, attempts: int) -> int:
    """Evaluations of a run of ``attempts``: train.py's own cadence (:class:`RunMonitor`) stepped batch by batch."""
    from dataclasses import replace

    from pharmapick.training.progress import RunMonitor
    from pharmapick.training.resume import Counters

    monitor = RunMonitor(replace(trainer, total_attempts=attempts, progress=False), Counters())
    count = 0
    while not monitor.done:
        monitor.collected(trainer.attempts_per_batch)
        count += monitor.evaluation_due()
    monitor.close()
    return count


def run(args: argparse.Namespace) -> dict:
    """Run the measured training and return the measured and projected bytes."""
    from omegaconf import OmegaConf

    from pharmapick.recording import read_log
    from pharmapick.training.config import TrainerConfig

    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [sys.executable, str(ROOT / "train.py"), f"trainer.total_attempts={args.attempts}"]
        cmd += ["trainer.progress=false", f"hydra.run.dir={run_dir}", *args.overrides]
        stage(f"train.py for {args.attempts} attempts in a temporary run directory, then its files are measured")
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=os.environ.copy())
        if proc.returncode != 0:
            raise SystemExit(f"error: train.py failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
        cfg = OmegaConf.load(run_dir / "config.yaml")
        t, ck = cfg.trainer, run_dir / "checkpoints"
        steps = sorted(ck.glob("step-*.torchrl"))
        replays = sorted(ck.glob("replay-*.torchrl"))
        agent_bytes = _bytes(steps[-1])
        rows = min(cfg.buffer.capacity, args.attempts)
        row_bytes = _bytes(replays[-1]) / rows if replays else 0.0
        log = read_log(run_dir / "episodes.mcap")
        episodes = len(log.episodes)
        mcap = _bytes(run_dir / "episodes.mcap")
        batches = math.ceil(args.attempts / t.attempts_per_batch)
        logs = _bytes(run_dir / "logs")
        measured = {
            "checkpoints": _bytes(ck),
            "episodes_mcap": mcap,
            "logs": logs,
            "total": _bytes(run_dir),
        }
    per_episode = mcap / max(episodes, 1)
    rec = cfg.recording
    train_recorded = {"all": args.target, "every_n": math.ceil(args.target / rec.every), "eval_only": 0}
    train_rec = train_recorded.get(rec.mode, 0)
    eval_rec = _evaluations(TrainerConfig(**OmegaConf.to_container(t)), args.target) * t.eval_episodes
    if rec.mode == "off":
        train_rec = eval_rec = 0
    keep = cfg.checkpoint.keep
    target_rows = min(cfg.buffer.capacity, args.target)
    projected = {
        "checkpoints": round((keep + 1) * agent_bytes + target_rows * row_bytes),
        "episodes_mcap": round(per_episode * (train_rec + eval_rec)),
        "logs": round(logs / batches * math.ceil(args.target / t.attempts_per_batch)),
    }
    projected["other"] = measured["total"] - measured["checkpoints"] - measured["episodes_mcap"] - measured["logs"]
    projected["total"] = sum(projected.values())
    arithmetic = {
        "checkpoints": f"({keep} + 1) x {agent_bytes} + {target_rows} x {row_bytes:.0f}",
        "episodes_mcap": f"{per_episode:.0f} x ({train_rec} + {eval_rec})",
        "logs": f"{logs / batches:.1f} x {math.ceil(args.target / t.attempts_per_batch)}",
    }
    return {
        "attempts": args.attempts,
        "measured_bytes": measured,
        "recorded_episodes": episodes,
        "target_attempts": args.target,
        "projected_bytes": projected,
        "arithmetic": arithmetic,
        "budget_bytes": BUDGET_BYTES,
        "within_budget": projected["total"] <= BUDGET_BYTES,
        "overrides": list(args.overrides),
    }
