"""One-line errors for bad command-line overrides, checked before Hydra starts a run.

Hydra's own messages for an unknown group option or a wrongly typed value span several lines and a stack of
context; users get ``error: algo=ppo: unknown option; valid: ddpg, sac, self_ddpg, self_ddpg_paper, td3``
instead. The composed config is then built (``OmegaConf.to_object``) and checked against the ranges and choices
its dataclasses declare (:mod:`pharmapick.validation`): ``error: trainer.batch_size=0: must be >= 1``. Multirun
value lists (``algo=ddpg,td3``, ``seed=range(3)``) are checked value by value, each with the other overrides at
their first value.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
import traceback
from collections.abc import Iterator
from pathlib import Path

from pharmapick.validation import ConfigError, first_violation, path_problem

GROUPS = ("algo", "env", "robot", "noise", "detector", "randomization", "faults", "logger", "experiment")
_VALUE_FLAGS = ("--config-path", "-cp", "--config-name", "-cn", "--config-dir", "-cd", "--package", "-p")
"""Hydra flags whose value is the next argument (and which change what is composed: then only main checks)."""
_RUN_DIRS = ("hydra.run.dir", "hydra.sweep.dir")


def group_options(conf_dir: Path, group: str) -> list[str]:
    """The options of config group `group` (its YAML files, those in subfolders as ``sub/name``), sorted."""
    root = conf_dir / group
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.yaml"))


def _override_args(argv: list[str]) -> list[str]:
    """The overrides in argv: every argument that is not a flag or a flag's value."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg in _VALUE_FLAGS:
            skip = True
        elif not arg.startswith("-"):
            out.append(arg)
    return out


def check_overrides(argv: list[str], conf_dir: Path) -> str | None:
    """An error message for the first bad override in argv (or for an option whose package is missing), or None."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import ValueType
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    if any(a.split("=", 1)[0] in _VALUE_FLAGS for a in argv):
        return None  # another config is composed: train.py's main checks it
    conf_dir = Path(conf_dir).resolve()
    multirun = any(a in ("-m", "--multirun") for a in argv)
    try:
        overrides = OverridesParser.create().parse_overrides(_override_args(argv))
    except HydraException as err:
        return one_line_error(err)
    alternatives: list[list[str]] = []  # per override: the override strings it stands for
    run_dir = None  # a named run directory that may hold a run to resume (checked before Hydra writes into it)
    for o in overrides:
        key = o.get_key_element()
        if o.is_hydra_override():
            value = o.get_value_string() if "=" in (o.input_line or "") else ""
            problem = path_problem(value, "output_dir") if key in _RUN_DIRS and "${" not in value else None
            if problem is not None:
                return f"{key}={value}: {problem}"
            if key == "hydra.run.dir" and not multirun and "${" not in value:
                run_dir = Path(value)
            continue
        if o.is_sweep_override():
            if not multirun:
                return f"{o.input_line}: several values need --multirun (-m); one list value is written key=[a,b]"
            if not o.is_discrete_sweep() or o.value_type == ValueType.GLOB_CHOICE_SWEEP:
                continue  # glob(...) and interval(...): Hydra expands them
            alternatives.append([f"{key}={v}" for v in o.sweep_string_iterator()])
        else:
            alternatives.append([o.input_line])
        if o.key_or_group in GROUPS and not o.is_delete():
            valid = group_options(conf_dir, o.key_or_group)
            for option in (a.split("=", 1)[1] for a in alternatives[-1]):
                if option not in valid and not (o.key_or_group == "experiment" and option == "null"):
                    return f"{o.key_or_group}={option}: unknown option; valid: {', '.join(valid)}"
    # The override syntax and the group options are checked: only composing needs the schema (and its imports:
    # the algorithms, the simulator), so a mistyped option is answered in well under a second.
    from pharmapick.training.config import register_configs
    from pharmapick.training.setup_checks import preflight

    register_configs()
    first = [alts[0] for alts in alternatives]
    variants = [first] + [first[:i] + [v] + first[i + 1 :] for i, alts in enumerate(alternatives) for v in alts[1:]]
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        for plain in variants:
            try:
                cfg = OmegaConf.to_object(compose(config_name="config", overrides=plain))
            except (HydraException, OmegaConfBaseException, ValueError) as err:
                message = one_line_error(err)
                unknown = re.search(r"Could not override '([^']+)'.*Key '[^']+' not in", message)
                return message + (did_you_mean(unknown.group(1), compose(config_name="config")) if unknown else "")
            problem = first_violation(cfg)
            if problem is not None:
                return str(problem)
            try:
                preflight(cfg, run_dir)
            except user_errors() as err:
                return one_line_error(err)
    return None


def did_you_mean(key: str, cfg) -> str:
    """``" (did you mean a.b.key?)"`` when ``key`` is not in the config ``cfg`` but keys of it end in its last part
    (e.g. ``interlock`` -> ``env.criteria.interlock``); else ``""``."""
    from omegaconf import OmegaConf

    leaf = key.split(".")[-1]
    found: list[str] = []

    def walk(node: dict, prefix: str) -> None:
        for name, child in node.items():
            path = f"{prefix}{name}"
            if isinstance(child, dict):
                walk(child, f"{path}.")
            if name == leaf and path != key:
                found.append(path)

    walk(OmegaConf.to_container(cfg, resolve=False, throw_on_missing=False), "")
    return f" (did you mean {' or '.join(sorted(found)[:3])}?)" if found else ""


def one_line_error(err: BaseException) -> str:
    """The most specific line of an error chain (OmegaConf puts the cause below Hydra's summary)."""
    parts = []
    e: BaseException | None = err
    while e is not None:
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        noise = first in ("", "None") or "$VALUE" in first or first.startswith("invalid literal")
        if not noise and first not in parts:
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


def user_errors() -> tuple[type[BaseException], ...]:
    """Errors of a user's setup, not of pharmapick (a config value, a checkpoint from another run or a corrupt one,
    an unreachable Ray cluster, a missing optional package): their one line says it all, no traceback is kept."""
    from pharmapick.training.checkpoint import CheckpointError
    from pharmapick.training.collection import BackendUnavailable
    from pharmapick.training.run_outputs import MissingPackage

    return ConfigError, CheckpointError, BackendUnavailable, MissingPackage


@contextlib.contextmanager
def one_line_errors(
    run_dir: Path, hydra_files: tuple[str, ...] = (".hydra", "train.log"), exit: bool = True
) -> Iterator[None]:
    """Inside train.py's Hydra job: any error the run raises prints ``error: <one line>`` and exits 2, as the
    checks before Hydra do, instead of Hydra's stack trace. A user's setup error (:func:`user_errors`: a config
    value, a checkpoint, a backend, a package) that came before the run wrote anything takes back what Hydra wrote
    into ``run_dir`` (``hydra_files``); any other error keeps its traceback in ``run_dir/error.txt`` and the line
    says so. ``HYDRA_FULL_ERROR=1`` lets the error through as it is (Hydra then prints the whole traceback).
    ``exit`` False (a job of a multirun): the line is printed and the error raised on, so the launcher records the
    failed job and runs the others."""
    try:
        yield
    except Exception as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        line = one_line_error(err) or type(err).__name__
        if isinstance(err, user_errors()):
            _take_back(run_dir, hydra_files)
        else:
            line = f"{type(err).__name__}: {line}"
            with contextlib.suppress(OSError):
                path = Path(run_dir) / "error.txt"
                partial = path.with_name(".error.txt.partial")  # written whole, then renamed: never half a file
                partial.write_text("".join(traceback.format_exception(err)))
                os.replace(partial, path)
                line += f" (traceback: {path})"
        print(f"error: {line}", file=sys.stderr)
        if not exit:
            raise
        sys.exit(2)


def _take_back(run_dir: Path, hydra_files: tuple[str, ...]) -> None:
    """Remove what Hydra wrote into ``run_dir`` (and the directory) when it holds nothing else."""
    if run_dir.is_dir() and not set(os.listdir(run_dir)) - set(hydra_files):
        for name in hydra_files:
            path = run_dir / name
            shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            run_dir.rmdir()
