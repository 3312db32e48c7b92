"""Run-directory provenance: resolved config, overrides, git SHA, package versions, the command line."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from pharmapick.recording import package_versions
from pharmapick.resources import repository_root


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


def write_provenance(run_dir: Path, cfg: DictConfig, overrides: list[str]) -> dict:
    """Write config.yaml, overrides.yaml, command.txt and provenance.json into the run directory."""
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
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    (run_dir / "overrides.yaml").write_text("\n".join(f"- {o}" for o in overrides) + "\n")
    (run_dir / "command.txt").write_text(info["command"] + "\n")
    (run_dir / "provenance.json").write_text(json.dumps(info, indent=2))
    return info
