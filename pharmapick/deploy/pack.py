"""Policy packs: a trained policy as the planner needs it, without the training's optimisers and replay.

A pack is two files side by side:

* ``policy.pt``: the agent's state (networks, their Polyak averages, the noise state, counters), written with
  ``torch.save`` and read back with ``weights_only=True`` (tensors and plain values only: no pickle of code);
* ``policy.json``: the training config, the source checkpoint (path, step, sha256 of ``policy.pt``), the command
  that made the pack, how the policy tells packs apart (``identity``: by the detector's class, or by the printed
  GS1 code for a policy trained on coded stock, with where its GTIN table comes from: :func:`identity_info`) and,
  when given, the policy's evaluation figures.

``python -m pharmapick.deploy pack checkpoint=RUN out=DIR [evaluation=result.json]`` writes one (both files staged
and renamed into place: a crash leaves no half-written pack); the package ships one in
``pharmapick/deploy/pretrained/`` (:meth:`~pharmapick.deploy.GraspPlanner.from_pretrained`).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from pharmapick.perception.detector.model import sha256_of

__all__ = [
    "PACK_FORMAT",
    "PolicySource",
    "identity_info",
    "load_pack",
    "pack_info",
    "pretrained_dir",
    "write_pack",
    "write_whole",
]

PACK_FORMAT = 1
WEIGHTS, META = "policy.pt", "policy.json"


@dataclass
class PolicySource:
    """What a planner is built from: the training config (a dict as a checkpoint's metadata holds it) and the
    agent's state (``agent.state_dict()``; a policy pack's has no optimizers)."""

    config: dict[str, Any]
    agent_state: dict[str, Any]
    origin: str
    """The checkpoint or pack it was read from (reported by ``/health`` and manifests)."""
    info: dict[str, Any] = field(default_factory=dict)
    """What the pack's ``policy.json`` or the export's ``manifest.json`` says beside the config (``/health``)."""


def pretrained_dir() -> Path:
    """The package's shipped pack."""
    with resources.as_file(resources.files("pharmapick.deploy") / "pretrained") as p:
        return Path(p)


def identity_info(catalogue, config: dict[str, Any], gtins: bool = False) -> dict[str, Any]:
    """How a policy of this training ``config`` (its catalogue ``catalogue``) tells packs apart, for ``policy.json``,
    export manifests and ``/health``: ``by`` ``detector`` (the detector's class names the drug: catalogue=paper) or
    ``code`` (trained on coded stock, catalogue=generated: the printed GS1 DataMatrix names it; plans need the
    full-resolution sensor, the tote's manifest and today), the catalogue's settings, its size and where its GTIN
    table comes from (with ``gtins``: the table itself, name -> GTIN)."""
    if not catalogue.coded:
        return {"by": "detector", "coded_stock": False, "skus": len(catalogue)}
    info = {
        "by": "code",
        "coded_stock": True,
        "catalogue": dict(config.get("catalogue") or {}),
        "skus": len(catalogue),
        "gtin_table": (
            "the training catalogue: regenerated from the catalogue settings above by "
            "pharmapick.sim.stock.make_catalogue (the planner does); a SKU outside it is given by the tote's manifest "
            "(name, gtin, size_mm) with each plan"
        ),
    }
    if gtins:
        info["gtins"] = {d.name: d.gtin for d in catalogue.drugs}
    return info


def write_whole(path: Path, write) -> None:
    """``write(tmp)`` to a temporary name beside ``path``, then rename it into place: a crash leaves no half file."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_pack(checkpoint: str | Path, out: str | Path, evaluation: dict | None = None) -> Path:
    """Write the pack of a training checkpoint into ``out``; returns ``out/policy.json``."""
    from pharmapick.sim.stock import make_catalogue
    from pharmapick.training.checkpoint import load_checkpoint

    state, meta, directory = load_checkpoint(checkpoint)
    config = meta["config"]
    catalogue = make_catalogue(config.get("catalogue"), (config.get("env") or {}).get("catalogue"))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    agent = {k: v for k, v in state["agent"].items() if k != "optimizers"}
    command_file = directory.parent.parent / "command.txt"  # the run's own command (train.py writes it)
    trained_by = f"python {command_file.read_text().strip()}" if command_file.is_file() else None
    write_whole(out / WEIGHTS, lambda p: torch.save(agent, p))
    info = {
        "pack_format": PACK_FORMAT,
        "algo": agent["algo"],
        "source": {
            "checkpoint": str(directory),
            "step": meta.get("step"),
            "run": meta.get("run", {}),
            "trained_by": trained_by,
        },
        "sha256": sha256_of(out / WEIGHTS),
        "command": "python -m pharmapick.deploy pack " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["pack"] else None,
        "evaluation": evaluation,
        "identity": identity_info(catalogue, config),
        "config": config,
    }
    write_whole(out / META, lambda p: p.write_text(json.dumps(info, indent=1, sort_keys=True) + "\n"))
    return out / META


def load_pack(path: str | Path | None = None) -> PolicySource:
    """Read a pack (a directory holding ``policy.json`` and ``policy.pt``, or either file; None: the shipped one);
    a missing, altered or foreign pack is a one-line error."""
    p = Path(path) if path is not None else pretrained_dir()
    directory = p if p.is_dir() else p.parent
    meta_path, weights = directory / META, directory / WEIGHTS
    for f in (meta_path, weights):
        if not f.is_file():
            raise FileNotFoundError(
                f"{f} not found: a policy pack is {META} + {WEIGHTS} (python -m pharmapick.deploy pack)"
            )
    try:
        info: dict[str, Any] = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{meta_path} is not valid JSON ({err.msg} at line {err.lineno})") from None
    if info.get("pack_format") != PACK_FORMAT:
        raise ValueError(f"{meta_path}: not a pharmapick policy pack of format {PACK_FORMAT}")
    if sha256_of(weights) != info.get("sha256"):
        raise ValueError(f"{weights} does not match the sha256 in {meta_path}: the pack is altered or half-copied")
    try:
        state = torch.load(weights, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - torch raises several types for a bad archive
        raise ValueError(
            f"{weights} cannot be read ({type(err).__name__}: {' '.join(str(err).split())[:160]})"
        ) from None
    return PolicySource(info["config"], state, str(directory), _without_config(info))


def pack_info(path: str | Path | None = None) -> dict[str, Any]:
    """The ``policy.json`` of a pack (None: the shipped one), without its config."""
    p = Path(path) if path is not None else pretrained_dir()
    return _without_config(json.loads(((p if p.is_dir() else p.parent) / META).read_text()))


def _without_config(info: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in info.items() if k != "config"}
