"""One-line errors for bad command-line overrides, checked before Hydra starts a run.

Hydra's own messages for an unknown group option or a wrongly typed value span several lines and a stack of
context; users get ``error: algo=ppo: unknown option; valid: ddpg, sac, self_ddpg, self_ddpg_paper, td3``
instead. Multirun value lists (``algo=ddpg,td3``) are checked value by value.
"""

from __future__ import annotations

import sys
from pathlib import Path

GROUPS = ("algo", "env", "robot", "noise", "detector", "logger", "experiment")


def group_options(conf_dir: Path, group: str) -> list[str]:
    """The options of config group `group` (its YAML files), sorted."""
    return sorted(p.stem for p in (conf_dir / group).glob("*.yaml"))


def _split(value: str) -> list[str]:
    if value.startswith(("range(", "choice(", "glob(", "interval(")):
        return []  # Hydra sweep functions: let Hydra expand them
    return [v.strip() for v in value.split(",")] if "," in value and not value.startswith("[") else [value]


def check_overrides(argv: list[str], conf_dir: Path) -> str | None:
    """An error message for the first bad override in argv (or for an option whose package is missing), or None."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from pharmapick.training.config import register_configs
    from pharmapick.training.session import missing_logger_package

    register_configs()
    plain: list[str] = []
    multirun = any(a in ("-m", "--multirun") for a in argv)
    for arg in argv:
        if arg.startswith("-") or "=" not in arg:
            continue
        key, value = arg.split("=", 1)
        key = key.lstrip("+~")
        if key.startswith("hydra.") or key.startswith("hydra/"):
            continue
        values = _split(value) if multirun else [value]
        if key in GROUPS:
            valid = group_options(conf_dir, key)
            for v in values:
                if v not in valid and not (key == "experiment" and v == "null"):
                    return f"{key}={v}: unknown option; valid: {', '.join(valid)}"
        if values:
            plain.append(f"{arg.split('=', 1)[0]}={values[0]}")
    try:
        with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
            dcfg = compose(config_name="config", overrides=plain)
    except (HydraException, OmegaConfBaseException, ValueError) as err:
        return one_line_error(err)
    return missing_logger_package(dcfg.logger.backend)


def one_line_error(err: BaseException) -> str:
    """The most specific line of an error chain (OmegaConf puts the cause below Hydra's summary)."""
    parts = []
    e: BaseException | None = err
    while e is not None:
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        if first and first not in parts and "$VALUE" not in first and not first.startswith("invalid literal"):
            parts.append(first)
        e = e.__cause__ or e.__context__
    msg = ": ".join(parts)
    if msg.startswith("Could not override"):
        msg += " (python train.py --help lists every key)"
    return msg


def validate_or_exit(argv: list[str], conf_dir: Path) -> None:
    """Print a one-line error and exit 2 when an override is bad; --help and Hydra flags pass through."""
    if any(a in ("--help", "-h", "--hydra-help", "--info", "--cfg", "-c") or a.startswith("--info") for a in argv):
        return
    msg = check_overrides(argv, conf_dir)
    if msg is not None:
        print(f"error: {msg}", file=sys.stderr)
        sys.exit(2)
