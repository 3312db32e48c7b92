"""What a run writes into its run directory besides checkpoints: provenance (resolved config, overrides, git SHA,
versions, command line), the metrics logger (csv | tensorboard | wandb) with its resume-safe series, and the MCAP
episode recorder.

Duplicate-free metric series across a resume.

A run killed after its last checkpoint has logged metrics past it; the resumed run logs those steps again. Before
it logs anything, :func:`drop_metrics_after` removes the abandoned tail: the CSV logger's files are cut at the
checkpoint's logger step (rewritten atomically), and the TensorBoard writer is opened with ``purge_step``, the
marker TensorBoard readers honour. The episode log does the same through its
``start_attempt`` metadata (:mod:`pharmapick.recording.reader`). W&B (offline) starts a new run per process, so a
resumed run is its own series there.
"""

from __future__ import annotations

import csv
import importlib.metadata
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from omegaconf import OmegaConf
from packaging.requirements import Requirement
from torchrl.record.loggers import CSVLogger, TensorboardLogger, get_logger

from pharmapick.recording import EpisodeRecorder, next_free_path, package_versions
from pharmapick.resources import repository_root
from pharmapick.training.config import LOGGER_PACKAGES, TrainConfig

__all__ = [
    "config_yaml",
    "drop_metrics_after",
    "git_sha",
    "make_logger",
    "make_recorder",
    "MissingPackage",
    "missing_logger_package",
    "plain_library_logs",
    "write_provenance",
]


def git_sha(repo: Path | None = None) -> str:
    """HEAD's SHA (with '-dirty' when the work tree has changes), or 'unknown' outside git or when installed."""
    cwd = repo or repository_root()
    if cwd is None:  # an installed package: its folder's git (if any) is not the package's
        return "unknown"
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=cwd, capture_output=True, text=True)
        return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def config_yaml(cfg: TrainConfig) -> str:
    """The run's config as it writes it (config.yaml, the MCAP metadata): the typed config itself, so what a run
    writes cannot drift from what it ran with (the composed DictConfig it came from writes the same text)."""
    return OmegaConf.to_yaml(OmegaConf.structured(cfg), resolve=True)


def write_provenance(run_dir: Path, config: str, overrides: list[str]) -> dict:
    """Write config.yaml (``config``, :func:`config_yaml`'s text), overrides.yaml, command.txt and provenance.json
    into the run directory."""
    run_dir.mkdir(parents=True, exist_ok=True)
    info = {
        "git_sha": git_sha(),
        "versions": package_versions(),
        "python": sys.version.split()[0],
        "machine": f"{platform.machine()} {platform.processor()}".strip(),
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "overrides": list(overrides),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    (run_dir / "config.yaml").write_text(config)
    (run_dir / "overrides.yaml").write_text("\n".join(f"- {o}" for o in overrides) + "\n")
    (run_dir / "command.txt").write_text(info["command"] + "\n")
    (run_dir / "provenance.json").write_text(json.dumps(info, indent=2))
    return info


class MissingPackage(ImportError):
    """An optional package a chosen option needs is not installed (the message says what to pip install)."""


def plain_library_logs(stream=None) -> bool:
    """TorchRL's console handler colours its lines with ANSI escape codes; where the console is not a terminal (a
    redirected ``train.py > log``, a CI log, a launcher's file) they are plain lines. Returns whether it changed."""
    import logging
    import sys

    stream = sys.stdout if stream is None else stream
    if getattr(stream, "isatty", lambda: False)():
        return False
    changed = False
    for handler in logging.getLogger("torchrl").handlers:
        if type(handler.formatter).__name__ == "_CustomFormatter":  # TorchRL's coloured one
            handler.setFormatter(logging.Formatter("%(asctime)s [%(name)s][%(levelname)s] %(message)s"))
            changed = True
    return changed


def missing_logger_package(backend: str) -> str | None:
    """A one-line error naming what to install when `backend`'s package cannot be imported, else None."""
    package = LOGGER_PACKAGES.get(backend)
    if package is None or importlib.util.find_spec(package) is not None:
        return None
    return f"logger={backend} needs the {package} package, not installed: pip install '{_requirement(package)}'"


def make_logger(cfg: TrainConfig, run_dir: Path):
    """TorchRL logger (csv | tensorboard | wandb) writing under the run directory (wandb: ``run_dir/wandb``)."""
    lc = cfg.logger
    missing = missing_logger_package(lc.backend)
    if missing is not None:
        raise MissingPackage(missing)
    kwargs = {}
    if lc.backend == "wandb":
        # get_logger hands only ``wandb_kwargs`` to wandb.init; the run's files go to its log_dir (the run directory).
        kwargs = {"wandb_kwargs": {"project": lc.project, "mode": lc.wandb_mode}}
    return get_logger(lc.backend, logger_name=str(run_dir), experiment_name="logs", **kwargs)


def make_recorder(cfg: TrainConfig, run_dir: Path, metadata: dict):
    """``episodes.mcap`` (or the next free ``episodes-0001.mcap`` when resuming) unless recording is off."""
    rc = cfg.recording
    if rc.mode == "off":
        return None
    path = next_free_path(run_dir, "episodes")
    return EpisodeRecorder(
        path,
        metadata=metadata,
        mode=rc.mode,
        every=rc.every if rc.mode == "every_n" else 1,
        image_format=rc.image_format,
    )


def _requirement(package: str) -> str:
    """pharmapick's own requirement for `package` (with its pinned version), else the bare name."""
    try:
        lines = importlib.metadata.requires("pharmapick") or []
    except importlib.metadata.PackageNotFoundError:
        lines = []
    pins = [Requirement(line) for line in lines]
    return next((f"{r.name}{r.specifier}" for r in pins if r.name == package and not r.marker), package)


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
