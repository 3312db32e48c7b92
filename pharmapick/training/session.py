"""The pieces of one training run that outlive a batch: counters, logger, recorder, checkpointing, resume."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from torchrl.record.loggers import get_logger

from pharmapick.recording import EpisodeRecorder, next_free_path
from pharmapick.training import checkpoint as ckpt
from pharmapick.training.config import TrainConfig


@dataclass
class Counters:
    """Progress counters; the x-axis of every metric is ``attempts`` (grasp attempts = env steps)."""

    attempts: int = 0
    updates: int = 0
    batches: int = 0
    best_success: float = -1.0
    last_eval: int = 0
    last_checkpoint: int = 0


def make_logger(cfg: TrainConfig, run_dir: Path):
    """TorchRL logger (csv | tensorboard | wandb) writing under the run directory."""
    lc = cfg.logger
    valid = ("csv", "tensorboard", "wandb")
    if lc.backend not in valid:
        raise ValueError(f"unknown logger backend {lc.backend!r}; valid: {', '.join(valid)}")
    kwargs = {}
    if lc.backend == "wandb":
        kwargs = {"project": lc.project, "mode": lc.wandb_mode, "save_dir": str(run_dir)}
    return get_logger(lc.backend, logger_name=str(run_dir), experiment_name="logs", **kwargs)


def make_recorder(cfg: TrainConfig, run_dir: Path, metadata: dict):
    """``episodes.mcap`` (or the next free ``episodes-0001.mcap`` when resuming) unless recording is off."""
    rc = cfg.recording
    if rc.mode == "off":
        return None
    path = next_free_path(run_dir, "episodes")
    mode = {"every_n": "every_n", "all": "all", "eval_only": "eval_only"}.get(rc.mode)
    if mode is None:
        raise ValueError(f"unknown recording.mode {rc.mode!r}; valid: all, every_n, eval_only, off")
    return EpisodeRecorder(path, metadata=metadata, mode=mode, every=rc.every if mode == "every_n" else 1)


def buffer_state(buffer) -> dict:
    """The filled part of the replay storage (in storage order) and the writer's cursor: the preallocated
    capacity is never written, so a checkpoint costs what the buffer holds."""
    n = len(buffer)
    return {"data": buffer.storage[:n].clone() if n else None, "writer": buffer._writer.state_dict()}


def load_buffer_state(buffer, state: dict) -> None:
    """Inverse of :func:`buffer_state` on a freshly built buffer of the same capacity."""
    if state["data"] is None:
        return
    data = state["data"]
    buffer.extend(data)  # fills slots 0..n-1 in storage order
    buffer._writer.load_state_dict(state["writer"])


def run_identity(cfg: TrainConfig) -> dict:
    """What a checkpoint must match to be resumed into this run."""
    return {"algo": cfg.algo.name, "scene": cfg.env.scene.name, "robot": cfg.robot.name}


def find_resume(cfg: TrainConfig, run_dir: Path) -> Path | None:
    """The checkpoint to resume from: ``resume=PATH`` or this run directory's checkpoints/last."""
    if cfg.resume:
        return ckpt.resolve(cfg.resume)
    last = run_dir / "checkpoints" / "last"
    return last if (last / ckpt.STATE_FILE).is_file() else None


def save(run_dir: Path, counters: Counters, agent, buffer, cfg: TrainConfig, logger_step: int, names) -> Path:
    """Write a complete checkpoint (see :mod:`pharmapick.training.checkpoint`)."""
    state = {
        "agent": agent.state_dict(),
        "counters": asdict(counters),
        "rng": ckpt.rng_state(),
        "replay_generator": buffer._rng.get_state() if getattr(buffer, "_rng", None) is not None else None,
        "logger_step": logger_step,
        "buffer_len": len(buffer),
    }
    meta = {"run": run_identity(cfg), "config": json.loads(json.dumps(asdict(cfg), default=str))}
    root = run_dir / "checkpoints"
    if cfg.buffer.save_with_checkpoint:
        state["buffer"] = buffer_state(buffer)
    out = ckpt.save_checkpoint(root, counters.attempts, state, meta, None, names)
    ckpt.prune(root, cfg.checkpoint.keep)
    return out


def restore(path: Path, agent, buffer, cfg: TrainConfig) -> tuple[Counters, int]:
    """Load a checkpoint into agent/buffer/RNGs; returns (counters, logger step)."""
    state, meta, directory = ckpt.load_checkpoint(path)
    ckpt.check_compatible(meta, **run_identity(cfg))
    agent.load_state_dict(state["agent"])
    if state.get("buffer") is not None:
        load_buffer_state(buffer, state["buffer"])
    elif state.get("buffer_len", 0):
        print(f"[pharmapick] checkpoint {directory} has no replay buffer: resuming with an empty one")
    if state.get("replay_generator") is not None and getattr(buffer, "_rng", None) is not None:
        buffer._rng.set_state(state["replay_generator"])
    ckpt.set_rng_state(state["rng"])
    return Counters(**state["counters"]), int(state["logger_step"])
