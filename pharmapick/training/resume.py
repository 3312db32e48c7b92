"""Checkpoint and resume of a training run: its counters, what a checkpoint must match to be resumed, saving and
restoring agent, replay buffer and random generators, the worker count a resumed ``auto`` run keeps (the file
format: :mod:`pharmapick.training.checkpoint`)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from pharmapick.training import checkpoint as ckpt
from pharmapick.training.config import TrainConfig, worker_count
from pharmapick.training.replay import buffer_state, load_buffer_state

__all__ = ["Counters", "check_resumable", "find_resume", "restore", "run_identity", "run_workers", "save"]


@dataclass
class Counters:
    """Progress counters; the x-axis of every metric is ``attempts`` (grasp attempts = env steps)."""

    attempts: int = 0
    updates: int = 0
    batches: int = 0
    best_success: float = -1.0
    last_eval: int = 0
    last_checkpoint: int = 0
    order_states: list[list[float]] = field(default_factory=list)
    """Each collection worker's scene between two requests after its last collected attempt
    (:meth:`~pharmapick.sim.task.PharmacyPick.scene_snapshot`): a resumed run's workers go on with their orders from
    there (``scene.order_size`` > 1; empty for a checkpoint older than work orders: each worker sets up a scene)."""


def run_identity(cfg: TrainConfig) -> dict:
    """What a checkpoint must match to be resumed into this run."""
    return {"algo": cfg.algo.name, "scene": cfg.env.scene.name, "robot": cfg.robot.name}


def find_resume(cfg: TrainConfig, run_dir: Path) -> Path | None:
    """The checkpoint to resume from: ``resume=PATH`` or this run directory's checkpoints/last."""
    if cfg.resume:
        return ckpt.resolve(cfg.resume)
    last = run_dir / "checkpoints" / "last"
    return ckpt.resolve(run_dir) if last.exists() or last.is_symlink() else None


def check_resumable(path: Path, cfg: TrainConfig) -> None:
    """Refuse, before anything is written or built, to resume ``path`` into a run of another algorithm, scene or
    robot (reads the checkpoint's manifest only)."""
    ckpt.check_compatible(ckpt.read_meta(path), **run_identity(cfg))


def run_workers(cfg: TrainConfig, resume_from: Path | None) -> TrainConfig:
    """``cfg`` with ``collector.workers=auto`` resolved to a count (which config.yaml then records): the count the
    resumed checkpoint's run collected with, else this machine's (:func:`~pharmapick.training.config.worker_count`);
    a resumed ``auto`` run keeps its streams whatever machine it moved to."""
    workers = _checkpoint_workers(resume_from) if cfg.collector.workers == "auto" and resume_from else None
    return replace(cfg, collector=replace(cfg.collector, workers=workers or worker_count(cfg)))


def _checkpoint_workers(checkpoint: Path) -> int | None:
    """The worker count the checkpoint's run collected with (a number since ``auto`` resolves at the start; None for
    a checkpoint that does not record one)."""
    workers = ckpt.read_meta(checkpoint).get("config", {}).get("collector", {}).get("workers")
    return workers if isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1 else None


def save(
    run_dir: Path, counters: Counters, agent, buffer, cfg: TrainConfig, logger_step: int, names, behaviour=None
) -> Path:
    """Write a checkpoint (see :mod:`pharmapick.training.checkpoint`); every save becomes ``last``, and
    ``"best" in names`` marks a new best eval success rate (``counters.best_success``); ``behaviour``: the policy
    an overlapped run's workers act with (one batch staler than the agent's), saved beside it."""
    progress = {"counters": asdict(counters), "logger_step": logger_step, "buffer_len": len(buffer)}
    meta = {"run": run_identity(cfg), "config": json.loads(json.dumps(asdict(cfg), default=str))}
    return ckpt.save_checkpoint(
        run_dir / "checkpoints",
        counters.attempts,
        agent.state_dict(),
        progress,
        meta,
        replay=buffer_state(buffer) if cfg.buffer.save_with_checkpoint else None,
        keep=cfg.checkpoint.keep,
        best_score=counters.best_success if "best" in names else None,
        behaviour_state=None if behaviour is None else behaviour.state_dict(),
    )


def restore(path: Path, agent, buffer, cfg: TrainConfig) -> tuple[Counters, int]:
    """Load a checkpoint into agent/buffer/RNGs; returns (counters, logger step)."""
    state, meta, directory = ckpt.load_checkpoint(path)
    ckpt.check_compatible(meta, **run_identity(cfg))
    agent.load_state_dict(state["agent"])
    replay = ckpt.load_replay(directory)
    if replay is not None:
        load_buffer_state(buffer, replay)
    elif state.get("buffer_len", 0):
        print(f"[pharmapick] checkpoint {directory} has no replay buffer: resuming with an empty one")
    ckpt.restore_rng(directory)  # last: nothing after it may draw from the global generators
    return Counters(**state["counters"]), int(state["logger_step"])
