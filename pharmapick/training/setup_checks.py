"""What a valid config still needs from the machine, checked before a run writes anything: the logger's package,
a Ray cluster that answers at ``collector.ray_address``, and a checkpoint to resume (``resume=`` or the run
directory's ``checkpoints/last``) that reads and fits this run. train.py's check before Hydra starts and
:func:`pharmapick.training.loop.train` both call :func:`preflight`; each part is checked again where it is used."""

from __future__ import annotations

from pathlib import Path

from pharmapick.training import checkpoint as ckpt
from pharmapick.training.collection import BackendUnavailable
from pharmapick.training.config import TrainConfig
from pharmapick.training.resume import check_resumable, find_resume
from pharmapick.training.run_outputs import MissingPackage, missing_logger_package

__all__ = ["preflight", "learning_problem"]


def learning_problem(cfg: TrainConfig) -> str | None:
    """Why a valid run would learn nothing (not an error: a smoke run may want it; the training loop logs it as a
    warning), or None: every attempt is a random warm-up one, or the replay never holds a batch."""
    t = cfg.trainer
    if t.total_attempts <= t.warmup_attempts:
        return (
            f"trainer.total_attempts={t.total_attempts} <= trainer.warmup_attempts={t.warmup_attempts}: every attempt "
            "acts at random and no update is made, the policy learns nothing (raise total_attempts or lower "
            "warmup_attempts)"
        )
    if t.total_attempts < t.batch_size:
        return (
            f"trainer.total_attempts={t.total_attempts} < trainer.batch_size={t.batch_size}: the replay never holds "
            "a batch, no update is made (raise total_attempts or lower batch_size)"
        )
    return None


def preflight(cfg: TrainConfig, run_dir: str | Path | None = None) -> Path | None:
    """Raise :class:`MissingPackage`, :class:`BackendUnavailable` or
    :class:`~pharmapick.training.checkpoint.CheckpointError` (one line each) for what this machine lacks; return
    the checkpoint the run resumes from (None: a fresh run). ``run_dir`` None: only ``resume=`` is looked at."""
    missing = missing_logger_package(cfg.logger.backend)
    if missing is not None:
        raise MissingPackage(missing)
    c = cfg.collector
    if c.backend == "ray" and c.ray_address is not None:
        from pharmapick.training.ray_collection import probe  # ray is an optional extra

        problem = probe(c.ray_address, c.ray_timeout_s)
        if problem is not None:
            raise BackendUnavailable(f"collector.ray_address={c.ray_address}: {problem.partition(': ')[2]}")
    if run_dir is not None:
        resume = find_resume(cfg, Path(run_dir))  # resume=, or the run directory's checkpoints/last
    else:
        resume = ckpt.resolve(cfg.resume) if cfg.resume else None
    if resume is not None:
        check_resumable(resume, cfg)
    return resume
