"""Where the package's run-time files are, the same in a repository checkout and in an installed package.

The Hydra configs live at the repository's top level (``conf/``, next to ``train.py``); a wheel ships a copy as
``pharmapick/conf`` (setup.py). The simulation's MJCF files are package data next to their loader (``sim/assets``).
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def config_dir() -> Path:
    """Hydra's config directory: the installed copy ``pharmapick/conf``, else the checkout's top-level ``conf/``."""
    candidates = (_PACKAGE / "conf", _PACKAGE.parent / "conf")
    for candidate in candidates:
        if (candidate / "config.yaml").is_file():
            return candidate
    tried = " or ".join(str(c / "config.yaml") for c in candidates)
    raise FileNotFoundError(f"pharmapick's Hydra configs are missing: no {tried} (reinstall the package)")


def repository_root() -> Path | None:
    """The checkout this package runs from (``pyproject.toml`` and ``conf/`` beside it), or None when installed."""
    root = _PACKAGE.parent
    return root if (root / "pyproject.toml").is_file() and (root / "conf" / "config.yaml").is_file() else None
