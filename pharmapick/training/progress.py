"""The training loop's book-keeping, out of the loop: counters, when to learn, evaluate and checkpoint, wall-time
figures (throughput, the share spent recording episodes) and the progress bar."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator

from tqdm import tqdm

from pharmapick.training.config import TrainerConfig
from pharmapick.training.resume import Counters

__all__ = ["RunMonitor", "schedule"]


class RunMonitor:
    """Cadence, timing and progress of one run, from ``trainer`` settings and the (possibly resumed) counters."""

    def __init__(self, trainer: TrainerConfig, counters: Counters) -> None:
        self.trainer, self.counters = trainer, counters
        self.bar = tqdm(
            total=trainer.total_attempts, initial=counters.attempts, disable=not trainer.progress, unit="attempt"
        )
        self._t_start, self._attempts_at_start = time.perf_counter(), counters.attempts
        self._t_recording = 0.0

    def collected(self, attempts: int) -> int:
        """Count a collected batch of ``attempts``; returns the index of its first episode."""
        first = self.counters.attempts
        self.counters.attempts += attempts
        self.counters.batches += 1
        self.bar.update(attempts)
        return first

    def learning(self, buffer_len: int) -> bool:
        """Past the random warm-up, and the replay buffer holds a batch."""
        t = self.trainer
        return self.counters.attempts >= t.warmup_attempts and buffer_len >= t.batch_size

    @contextlib.contextmanager
    def recording(self) -> Iterator[None]:
        """Time the block as episode recording (reported as ``time/recording_fraction``)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._t_recording += time.perf_counter() - t0

    def _elapsed(self) -> float:
        return max(time.perf_counter() - self._t_start, 1e-9)

    def attempts_per_s(self) -> float:
        """Attempts per second of wall time since this process started the loop (start-up excluded)."""
        return (self.counters.attempts - self._attempts_at_start) / self._elapsed()

    def throughput(self) -> dict[str, float]:
        """The per-batch time metrics and the update count."""
        return {
            "time/recording_fraction": self._t_recording / self._elapsed(),
            "time/attempts_per_s": self.attempts_per_s(),
            "train/updates": float(self.counters.updates),
        }

    def progress(self, metrics: dict[str, float]) -> None:
        """Show success, sigma and throughput on the progress bar."""
        self.bar.set_postfix(
            success=f"{metrics['train/success_rate']:.2f}",
            sigma=f"{metrics.get('train/sigma', 0):.3f}",
            aps=f"{metrics['time/attempts_per_s']:.1f}",
        )

    @property
    def done(self) -> bool:
        """All ``total_attempts`` attempts collected."""
        return self.counters.attempts >= self.trainer.total_attempts

    def evaluation_due(self) -> bool:
        """Every ``eval_every`` attempts and at the end; marks the evaluation (and its checkpoint) as done."""
        c, every = self.counters, self.trainer.eval_every
        if not ((every and c.attempts - c.last_eval >= every) or self.done):
            return False
        c.last_eval = c.last_checkpoint = c.attempts
        return True

    def checkpoint_due(self) -> bool:
        """Every ``checkpoint_every`` attempts; marks the checkpoint as done."""
        c, every = self.counters, self.trainer.checkpoint_every
        if not (every and c.attempts - c.last_checkpoint >= every):
            return False
        c.last_checkpoint = c.attempts
        return True

    def close(self) -> None:
        """Close the progress bar."""
        self.bar.close()


def schedule(trainer: TrainerConfig) -> tuple[int, list[int]]:
    """The attempts a run of ``trainer`` trains (whole batches: the collector rounds ``total_attempts`` up to a
    multiple of ``attempts_per_batch``) and the attempt counts after which it evaluates, from the monitor's own rule."""
    batch = trainer.attempts_per_batch
    total = -(-trainer.total_attempts // batch) * batch
    monitor = RunMonitor(dataclasses.replace(trainer, progress=False), Counters())
    evaluations = []
    while monitor.counters.attempts < total:
        monitor.collected(batch)
        if monitor.evaluation_due():
            evaluations.append(monitor.counters.attempts)
    monitor.close()
    return total, evaluations
