"""Checkpoints: ``checkpoints/step_XXXXXX``, ``last`` and ``best`` in the run directory, written atomically.

A checkpoint is a directory holding ``state.pt`` (networks, targets, optimisers, noise sigma and RNG,
counters, logger step, RNG states of torch/numpy/python, the env's episode counter and the replay sampler's
generator), ``buffer/`` (the replay buffer, optional) and ``meta.json`` (config, versions, step). It is
written under a temporary name and renamed into place, so a crash never leaves a half-written checkpoint;
``last``/``best`` are replaced the same way.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch

STATE_FILE = "state.pt"
META_FILE = "meta.json"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupt or from an incompatible run."""


def rng_state() -> dict:
    """Global RNG states (python, numpy legacy, torch)."""
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def set_rng_state(state: dict) -> None:
    """Restore what :func:`rng_state` captured."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def _atomic_replace_dir(tmp: Path, final: Path) -> None:
    """Move a finished temp dir into place, replacing an older `final` without a window where neither exists."""
    if final.exists():
        old = final.with_name(final.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old)
    else:
        tmp.rename(final)


def save_checkpoint(root: Path, step: int, state: dict, meta: dict, buffer=None, names=("last",)) -> Path:
    """Write checkpoints/step_XXXXXX and copy it to each of `names` (last, best), atomically."""
    root.mkdir(parents=True, exist_ok=True)
    if not os.access(root, os.W_OK):
        raise CheckpointError(f"checkpoint directory {root} is not writable")
    final = root / f"step_{step:06d}"
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp_step_{step:06d}_", dir=root))
    try:
        torch.save(state, tmp / STATE_FILE)
        if buffer is not None:
            buffer.dumps(str(tmp / "buffer"))
        (tmp / META_FILE).write_text(json.dumps({**meta, "step": step}, indent=2, default=str))
        _atomic_replace_dir(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for name in names:
        alias_tmp = Path(tempfile.mkdtemp(prefix=f".tmp_{name}_", dir=root))
        shutil.rmtree(alias_tmp)
        shutil.copytree(final, alias_tmp)
        _atomic_replace_dir(alias_tmp, root / name)
    return final


def prune(root: Path, keep: int) -> None:
    """Delete all but the newest `keep` step_XXXXXX checkpoints (last and best are separate copies)."""
    steps = sorted(p for p in root.glob("step_*") if p.is_dir())
    for p in steps[: max(len(steps) - keep, 0)]:
        shutil.rmtree(p, ignore_errors=True)


def resolve(path: str | os.PathLike) -> Path:
    """A checkpoint directory from a checkpoint path or a run directory (its checkpoints/last)."""
    p = Path(path)
    if (p / STATE_FILE).is_file():
        return p
    if (p / "checkpoints" / "last" / STATE_FILE).is_file():
        return p / "checkpoints" / "last"
    if not p.exists():
        raise CheckpointError(f"resume path {p} does not exist")
    raise CheckpointError(f"{p} is not a checkpoint (no {STATE_FILE}) nor a run directory with checkpoints/last")


def load_checkpoint(path: str | os.PathLike) -> tuple[dict, dict, Path]:
    """(state, meta, directory); a corrupt or truncated file is a CheckpointError naming it."""
    d = resolve(path)
    try:
        meta = json.loads((d / META_FILE).read_text())
    except (OSError, ValueError) as err:
        raise CheckpointError(f"checkpoint {d}: cannot read {META_FILE} ({err})") from None
    try:
        state = torch.load(d / STATE_FILE, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises several types for a truncated/corrupt zip
        raise CheckpointError(f"checkpoint {d / STATE_FILE} is corrupt or truncated ({type(err).__name__})") from None
    return state, meta, d


def check_compatible(meta: dict, algo: str, scene: str, robot: str) -> None:
    """Refuse to resume into a different algorithm, scene or robot."""
    was = meta.get("run", {})
    for key, now in (("algo", algo), ("scene", scene), ("robot", robot)):
        if key in was and was[key] != now:
            raise CheckpointError(
                f"checkpoint was trained with {key}={was[key]!r} but this run has {key}={now!r}; "
                f"resume with {key}={was[key]} or start a new run directory"
            )
