"""The README's usage blocks as written: every ``train.py`` line's overrides compose (the check train.py makes before
Hydra starts: groups, options, keys and values) and every ``python -m`` module exists. Running each command is the
slow part the newcomer issue still asks for; this catches a README line that no longer matches the configs."""

import importlib.util
import re
import shlex
from pathlib import Path

import pytest

from pharmapick.training.command_line import check_overrides

ROOT = Path(__file__).resolve().parents[1]
NEEDS_A_GPU = {"trainer.device=cuda"}
"""README lines for a machine with a GPU (answered with a one-line error here)."""


def readme_commands(with_scripts: bool = False) -> list[list[str]]:
    """Each ``.venv/bin/python ...`` command of the README's code blocks as words (continuations joined, comments
    and ``&&`` chains split off), but the test command itself (``-m pytest``); ``with_scripts``: also the package's
    console scripts (``.venv/bin/pharmapick-serve ...`` as ``["pharmapick-serve", ...]``)."""
    out, blocks, inside = [], [], False
    for line in (ROOT / "README.md").read_text().splitlines():
        if line.startswith("```"):
            inside = not inside
            if inside:
                blocks.append([])
        elif inside:
            blocks[-1].append(line)
    for block in blocks:
        for line in re.sub(r"\\\n\s*", " ", "\n".join(block)).splitlines():
            line = re.split(r"\s#", line)[0]
            for part in line.split("&&"):
                if not part.strip().startswith(".venv/bin/"):
                    continue
                words = shlex.split(part.strip())
                if words[0] == ".venv/bin/python" and words[1:3] != ["-m", "pytest"]:
                    out.append(words[1:])
                elif with_scripts and words[0].startswith(".venv/bin/pharmapick"):
                    out.append([words[0].removeprefix(".venv/bin/"), *words[1:]])
    return out


COMMANDS = readme_commands()


def test_the_readme_has_its_usage_commands():
    assert sum(c[0] == "train.py" for c in COMMANDS) >= 10 and sum(c[0] == "-m" for c in COMMANDS) >= 25


@pytest.mark.parametrize("words", [c for c in COMMANDS if c[0] == "train.py"], ids=" ".join)
def test_each_train_line_composes(words):
    args = [w for w in words[1:] if w != "--help"]
    problem = check_overrides(args, ROOT / "conf")
    if set(args) & NEEDS_A_GPU and problem is not None:  # valid with CUDA; without, the check says so in one line
        assert "CUDA" in problem and "\n" not in problem
        return
    assert problem is None, f"README: train.py {' '.join(args)}: {problem}"


@pytest.mark.parametrize("words", [c for c in COMMANDS if c[0] == "-m"], ids=" ".join)
def test_each_module_line_names_a_module(words):
    assert importlib.util.find_spec(words[1]) is not None, f"README: python -m {words[1]}: no such module"
