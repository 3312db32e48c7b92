"""The pieces of one training run that outlive a batch: counters, logger, recorder, checkpointing, resume."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from packaging.requirements import Requirement
from tensordict import TensorDict
from torchrl.record.loggers import get_logger

from pharmapick.recording import EpisodeRecorder, next_free_path
from pharmapick.training import checkpoint as ckpt
from pharmapick.training.config import LOGGER_PACKAGES, TrainConfig
from pharmapick.validation import require_valid


@dataclass
class Counters:
    """Progress counters; the x-axis of every metric is ``attempts`` (grasp attempts = env steps)."""

    attempts: int = 0
    updates: int = 0
    batches: int = 0
    best_success: float = -1.0
    last_eval: int = 0
    last_checkpoint: int = 0


def _requirement(package: str) -> str:
    """pharmapick's own requirement for `package` (with its pinned version), else the bare name."""
    try:
        lines = importlib.metadata.requires("pharmapick") or []
    except importlib.metadata.PackageNotFoundError:
        lines = []
    pins = [Requirement(line) for line in lines]
    return next((f"{r.name}{r.specifier}" for r in pins if r.name == package and not r.marker), package)


def missing_logger_package(backend: str) -> str | None:
    """A one-line error naming what to install when `backend`'s package cannot be imported, else None."""
    package = LOGGER_PACKAGES.get(backend)
    if package is None or importlib.util.find_spec(package) is not None:
        return None
    return f"logger={backend} needs the {package} package, not installed: pip install '{_requirement(package)}'"


def make_logger(cfg: TrainConfig, run_dir: Path):
    """TorchRL logger (csv | tensorboard | wandb) writing under the run directory (wandb: ``run_dir/wandb``)."""
    lc = cfg.logger
    require_valid(lc, "logger")  # the backend is one of LOGGER_PACKAGES (LoggerConfig declares it)
    missing = missing_logger_package(lc.backend)
    if missing is not None:
        raise ImportError(missing)
    kwargs = {}
    if lc.backend == "wandb":
        # get_logger hands only ``wandb_kwargs`` to wandb.init; the run's files go to its log_dir (the run directory).
        kwargs = {"wandb_kwargs": {"project": lc.project, "mode": lc.wandb_mode}}
    return get_logger(lc.backend, logger_name=str(run_dir), experiment_name="logs", **kwargs)


def make_recorder(cfg: TrainConfig, run_dir: Path, metadata: dict):
    """``episodes.mcap`` (or the next free ``episodes-0001.mcap`` when resuming) unless recording is off."""
    rc = cfg.recording
    require_valid(rc, "recording")
    if rc.mode == "off":
        return None
    path = next_free_path(run_dir, "episodes")
    return EpisodeRecorder(path, metadata=metadata, mode=rc.mode, every=rc.every if rc.mode == "every_n" else 1)


def buffer_state(buffer) -> dict | None:
    """``buffer.state_dict()`` (writer cursor, sampler, generator, ...) with the storage cut to its filled rows,
    in storage order: the preallocated capacity is never written. None for an empty buffer."""
    n = len(buffer)
    if not n:
        return None
    state = buffer.state_dict()
    state["_storage"] = {"rows": buffer.storage[:n].to_dict(), "len": n}
    return state


def load_buffer_state(buffer, state: dict) -> None:
    """Inverse of :func:`buffer_state` on a freshly built, empty buffer of the same capacity."""
    if len(buffer):
        raise ValueError(f"load_buffer_state needs an empty buffer, this one holds {len(buffer)} transitions")
    rows = state["_storage"]
    buffer.extend(TensorDict(rows["rows"], batch_size=[rows["len"]]))  # slots 0..n-1, in storage order
    # The storage now holds the rows: hand its own state back, the rest of the buffer's state comes from the save.
    buffer.load_state_dict({**state, "_storage": buffer.storage.state_dict()})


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


def save(run_dir: Path, counters: Counters, agent, buffer, cfg: TrainConfig, logger_step: int, names) -> Path:
    """Write a checkpoint (see :mod:`pharmapick.training.checkpoint`); every save becomes ``last``, and
    ``"best" in names`` marks a new best eval success rate (``counters.best_success``)."""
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
