"""Duplicate-free metric series across a resume.

A run killed after its last checkpoint has logged metrics past it; the resumed run logs those steps again. Before
it logs anything, :func:`drop_metrics_after` removes the abandoned tail: the CSV logger's files are cut at the
checkpoint's logger step (rewritten atomically), and the TensorBoard writer is opened with ``purge_step``, the
marker TensorBoard readers honour. The episode log does the same through its
``start_attempt`` metadata (:mod:`pharmapick.recording.reader`). W&B (offline) starts a new run per process, so a
resumed run is its own series there.
"""

from __future__ import annotations

import csv
import os
import tempfile
from pathlib import Path

from torchrl.record.loggers import CSVLogger, TensorboardLogger

__all__ = ["drop_metrics_after"]


def _cut_csv(path: Path, step: int) -> int:
    """Keep the rows of one scalar file logged at or before ``step``; returns how many were dropped."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [r for r in rows if r and float(r[0]) <= step]
    if len(keep) == len(rows):
        return 0
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w", newline="") as f:
        csv.writer(f).writerows(keep)
    os.replace(tmp, path)
    return len(rows) - len(keep)


def drop_metrics_after(logger, step: int) -> int:
    """Remove what ``logger`` holds past ``step`` (call before the resumed run logs); returns the rows dropped
    (CSV) or 0 (TensorBoard marks them instead, other loggers keep one series per run)."""
    if isinstance(logger, CSVLogger):
        scalars = Path(logger.experiment.log_dir) / "scalars"
        return sum(_cut_csv(p, step) for p in sorted(scalars.rglob("*.csv")))
    if isinstance(logger, TensorboardLogger):
        from torch.utils.tensorboard import SummaryWriter

        # A writer opened with purge_step marks its file so that readers drop every earlier event at a step >=
        # purge_step; the logger's own writer (opened without it, nothing written yet) is swapped for one.
        log_dir = logger.experiment.log_dir
        if len(list(Path(log_dir).glob("events.out.tfevents.*"))) <= 1:
            return 0  # only the new writer's own file: nothing logged before
        logger.experiment.close()
        logger.experiment = SummaryWriter(log_dir=log_dir, purge_step=step + 1)
    return 0
