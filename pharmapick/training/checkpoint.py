"""Checkpoints in ``<run>/checkpoints``, written with :mod:`torchrl.checkpoint` (no pickle anywhere).

Layout::

    step-000000000208.torchrl    torchrl Checkpoint archive (ZIP): manifest.json (meta: run, config, step)
                                   agent     agent.state_dict(): tensors as TensorDict memmaps, the rest JSON
                                   progress  counters, logger step, buffer length (JSON)
                                   rng       GlobalRNGState: python, numpy, torch (and CUDA) generators
    step-000000000416.torchrl    ... the newest ``checkpoint.keep`` plus the best (CheckpointRotation keep_best)
    replay-000000000608.torchrl  the replay buffer, for ``last``'s step only
    last -> step-000000000608.torchrl    relative symlinks, replaced atomically
    best -> step-000000000416.torchrl

Only the newest save holds the replay buffer (exact resume needs it, evaluation does not), so a run costs
``keep`` agents plus one buffer on disk, whatever its length. A save writes ``replay-S``, then ``step-S``
(each staged and renamed into place by ``Checkpoint.save``), then points ``last`` at ``step-S``: that
``os.replace`` of a symlink is the commit. Until it happens ``last`` and its replay are untouched, so a crash
never leaves a half-written checkpoint as ``last``; pruning and removing the older replay come after it.
Resuming restores the replay that belongs to ``last``; an older step checkpoint resumes with an empty buffer
(a warning says so). Archives rather than directories because reading a ZIP member checks its CRC-32: a
truncated or bit-flipped file is an error, where a directory's short memmap file would load as garbage.

Two parts of TorchRL's kit are not used as is. The replay buffer is not registered as a component directly:
its ``dump``/``load`` (what ``DumpLoadCheckpointAdapter`` calls) write the storage's whole preallocated
capacity (164 MB for the default 20,000 slots, however few are filled) and pickle the prefetch queue
(``prefetch.pkl``, read back with ``pickle.load``), and its ``state_dict()`` holds the whole capacity too. It
is stored as ``buffer.state_dict()`` with the storage entry cut to the filled rows (see
:func:`pharmapick.training.replay.buffer_state`), through the same ``StateDictCheckpointAdapter`` as the
agent. And ``CheckpointRotation.save`` prunes before the caller can repoint ``last``, which with ``keep=1``
deletes the checkpoint ``last`` still names; so step checkpoints are written with ``Checkpoint.save`` under
the rotation's own names (``{prefix}-{step:012d}.torchrl``) and the rotation prunes (``keep_last``,
``keep_best``) after the commit. ``CheckpointRotation`` has no on-disk alias either, hence the ``last`` and
``best`` symlinks, which keep ``checkpoint=RUN/checkpoints/last`` (or ``best``) a path users can pass.
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path
from typing import Any

from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState
from torchrl.checkpoint import CheckpointError as TorchRLCheckpointError

FORMAT = 2
"""``meta["pharmapick_format"]``; format 1 was ``state.pt`` + ``meta.json`` (torch.save with pickle)."""
STEP_PREFIX, REPLAY_PREFIX = "step", "replay"
BEST_KEY = "best_eval_success"
"""Manifest metadata of a checkpoint that set a new best eval success rate (absent on the others)."""
BEHAVIOUR_KEY = "has_behaviour"
"""Manifest metadata of a checkpoint that holds an overlapped run's acting weights (``behaviour``)."""


class CheckpointError(TorchRLCheckpointError):
    """A checkpoint is missing, corrupt, from an older format or from an incompatible run."""


class StateDict:
    """A checkpoint component holding a plain state dict (what ``agent.state_dict()`` returns) both ways."""

    def __init__(self, state: dict | None = None) -> None:
        self.state = state

    def state_dict(self) -> dict:
        """The held state."""
        return self.state

    def load_state_dict(self, state: dict) -> None:
        """Keep the loaded state."""
        self.state = state


def _entry(root: Path, prefix: str, step: int) -> Path:
    return root / f"{prefix}-{step:012d}.torchrl"  # the name CheckpointRotation gives an archive and recognises


def _steps(root: Path, keep: int = 1) -> CheckpointRotation:
    return CheckpointRotation(root, keep_last=max(keep, 1), keep_best=(BEST_KEY, "max"), prefix=STEP_PREFIX)


def _point(link: Path, target: Path | None) -> None:
    """Make ``link`` a relative symlink to ``target`` (None: remove it), replacing the old one atomically."""
    if target is None:
        if link.is_symlink():
            link.unlink()
        return
    tmp = link.with_name(f".{link.name}.tmp-{uuid.uuid4().hex}")
    os.symlink(target.name, tmp)
    try:
        os.replace(tmp, link)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _step_of(path: Path) -> int | None:
    try:
        return int(Checkpoint.manifest(path)["metadata"]["step"])
    except (TorchRLCheckpointError, OSError, KeyError, TypeError, ValueError):
        return None


def _remove(path: Path) -> None:
    """Delete a checkpoint; renamed to a hidden name first, so it never lies half-deleted under its own."""
    tombstone = path.with_name(f".{path.name}.delete-{uuid.uuid4().hex}")
    os.replace(path, tombstone)
    if tombstone.is_dir():
        shutil.rmtree(tombstone)
    else:
        tombstone.unlink()


def save_checkpoint(
    root: Path,
    step: int,
    agent_state: dict,
    progress: dict,
    meta: dict,
    replay: dict | None = None,
    keep: int = 3,
    best_score: float | None = None,
    behaviour_state: dict | None = None,
) -> Path:
    """Write ``replay-S`` (if given) and ``step-S``, point ``last`` at it, then :func:`prune` to ``keep``.

    ``best_score`` is the eval success rate when this checkpoint is a new best (``best`` then points at it);
    ``behaviour_state``: the weights an overlapped run's workers act with (:func:`load_behaviour`)."""
    root.mkdir(parents=True, exist_ok=True)
    if not os.access(root, os.W_OK):
        raise CheckpointError(f"checkpoint directory {root} is not writable")
    meta = {**meta, "pharmapick_format": FORMAT, "step": step}
    if best_score is not None:
        meta[BEST_KEY] = float(best_score)
    replay_path = _entry(root, REPLAY_PREFIX, step)
    if replay is not None:
        Checkpoint(format="archive", replay=StateDict(replay)).save(replay_path, metadata={"step": step})
    elif replay_path.exists():  # left by an interrupted save of this step: not this save's buffer
        _remove(replay_path)
    final = _entry(root, STEP_PREFIX, step)
    components = {"agent": StateDict(agent_state), "progress": dict(progress), "rng": GlobalRNGState()}
    if behaviour_state is not None:
        components["behaviour"] = StateDict(behaviour_state)
        meta[BEHAVIOUR_KEY] = True
    Checkpoint(format="archive", **components).save(final, metadata=meta)
    _point(root / "last", final)  # the commit
    prune(root, keep)
    return final


def prune(root: Path, keep: int) -> None:
    """Keep the newest ``keep`` step checkpoints up to ``last``, the best one, and only ``last``'s replay.

    Checkpoints newer than ``last`` belong to an abandoned future (a run resumed from an older checkpoint into
    the same directory, or a save interrupted before its commit) and are removed, as are hidden entries: the
    staging files, temporary links and tombstones a killed save leaves (a finished save leaves none)."""
    for path in root.glob(".*"):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    now = _step_of(root / "last")
    steps = _steps(root, keep)
    if now is not None:
        for path in steps.checkpoints():
            if (_step_of(path) or 0) > now:
                _remove(path)
    steps.prune()
    _point(root / "best", steps.best())
    keep_replay = _entry(root, REPLAY_PREFIX, now).name if now is not None else None
    for path in CheckpointRotation(root, keep_last=1, prefix=REPLAY_PREFIX).checkpoints():
        if path.name != keep_replay:
            _remove(path)


def _old_format(p: Path) -> bool:
    return (p / "state.pt").is_file() and not (p / "manifest.json").exists()


def _reason(err: BaseException) -> str:
    return f"{type(err).__name__}: {' '.join(str(err).split())[:200]}"


def resolve(path: str | os.PathLike) -> Path:
    """A checkpoint from a checkpoint path, a run directory (its ``checkpoints/last``) or its ``checkpoints``."""
    p = Path(path)
    for candidate in (p, p / "checkpoints" / "last", p / "last"):
        if _old_format(candidate):
            raise CheckpointError(
                f"{candidate} is a checkpoint from an older pharmapick format (state.pt + meta.json, read with "
                "pickle), which this version does not load; retrain, or evaluate it with pharmapick <= b298c9b"
            )
        if candidate.is_file() or (candidate / "manifest.json").is_file():  # an archive or a directory
            try:
                Checkpoint.manifest(candidate)
            except (TorchRLCheckpointError, OSError, ValueError) as err:
                raise CheckpointError(f"checkpoint {candidate} is corrupt or truncated ({_reason(err)})") from None
            return candidate.resolve()
        if candidate.is_symlink():
            raise CheckpointError(f"{candidate} points to {os.readlink(candidate)}, which does not exist")
    if not p.exists():
        raise CheckpointError(f"checkpoint path {p} does not exist")
    raise CheckpointError(f"{p} is not a checkpoint nor a run directory with checkpoints/last")


def _load(directory: Path, **components: Any) -> dict:
    """Load ``components`` (name -> target object) from a checkpoint; any read error is one CheckpointError."""
    try:
        # onto the CPU: a checkpoint of a cuda learner reads anywhere; resuming copies into the networks' device
        result = Checkpoint(**components).load(directory, components=list(components), map_location="cpu")
    except Exception as err:  # truncated memmaps, bad JSON, missing payload files: several types
        raise CheckpointError(f"checkpoint {directory} is corrupt or truncated ({_reason(err)})") from None
    return result.values


def read_meta(path: str | os.PathLike) -> dict:
    """The metadata of a pharmapick checkpoint (run identity, config), without loading its tensors."""
    d = resolve(path)
    meta = Checkpoint.manifest(d)["metadata"]
    if meta.get("pharmapick_format") != FORMAT:
        raise CheckpointError(f"{d} is a torchrl checkpoint but not one written by pharmapick (format {FORMAT})")
    return meta


def load_checkpoint(path: str | os.PathLike) -> tuple[dict, dict, Path]:
    """(state, meta, directory) without touching any RNG: ``state`` holds ``agent`` (what
    ``agent.state_dict()`` returned), ``counters``, ``logger_step`` and ``buffer_len``."""
    d = resolve(path)
    meta = read_meta(d)
    agent = StateDict()
    progress = _load(d, agent=agent, progress={})["progress"]
    return {"agent": agent.state, **progress}, meta, d


def load_behaviour(directory: Path) -> dict | None:
    """The weights the collection workers of an overlapped run were acting with at the save (one batch staler than
    the agent's: a resumed run's first collection acts with them, as the uninterrupted run's did), or None."""
    if not read_meta(directory).get(BEHAVIOUR_KEY):
        return None
    holder = StateDict()
    _load(directory, behaviour=holder)
    return holder.state


def load_replay(directory: Path) -> dict | None:
    """The replay buffer state saved with the step checkpoint ``directory``, or None if it has none."""
    step = _step_of(directory)
    replay = _entry(directory.parent, REPLAY_PREFIX, step) if step is not None else None
    if replay is None or not replay.exists():
        return None
    if _step_of(replay) != step:
        raise CheckpointError(f"replay checkpoint {replay} is corrupt or truncated (unreadable manifest)")
    holder = StateDict()
    _load(replay, replay=holder)
    return holder.state


def restore_rng(directory: Path) -> None:
    """Set the python/numpy/torch global generators to their state at the save."""
    _load(directory, rng=GlobalRNGState())


def check_compatible(meta: dict, algo: str, scene: str, robot: str) -> None:
    """Refuse to resume into a different algorithm, scene or robot."""
    was = meta.get("run", {})
    for key, now in (("algo", algo), ("scene", scene), ("robot", robot)):
        if key in was and was[key] != now:
            raise CheckpointError(
                f"checkpoint was trained with {key}={was[key]!r} but this run has {key}={now!r}; "
                f"resume with {key}={was[key]} or start a new run directory"
            )
