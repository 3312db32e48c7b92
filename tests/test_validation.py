"""Declared ranges and choices (pharmapick.validation): the messages, the walk, and that the schema declares them."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from pharmapick.agents import ALGORITHMS, algo_config
from pharmapick.sim.outcomes import GraspCriteria
from pharmapick.sim.scenes import SceneConfig
from pharmapick.training.command_line import check_overrides
from pharmapick.training.config import TrainConfig
from pharmapick.validation import (
    Allowed,
    OneLineParser,
    Violation,
    allowed,
    checked,
    fields_of,
    setting,
    validate,
)

CONF = Path(__file__).resolve().parents[1] / "conf"

# String fields that are labels, not choices (algo.name is checked against the registry by AlgoConfig.constraints).
FREE_TEXT = {"algo.name", "algo.variant", "env.scene.name", "logger.project", "algo.network.observation_key"}
FREE_TEXT |= {"collector.ray_address"}  # host:port or auto: cli.preflight probes the cluster
FREE_TEXT |= {"env.randomization.name", "env.faults.name"}  # labels: the presets they came from
FREE_TEXT |= {"env.randomization.calibration"}  # truth | estimate | a .json path: RandomizationConfig.constraints
FREE_TEXT |= {"catalogue.today"}  # an ISO date: CatalogueConfig.constraints


@pytest.mark.parametrize(
    ("rule", "value", "problem"),
    [
        (Allowed(ge=1), 0, "must be >= 1"),
        (Allowed(ge=1), 1, None),
        (Allowed(gt=0), 0.0, "must be > 0"),
        (Allowed(le=4096), 4097, "must be <= 4096"),
        (Allowed(ge=0, le=1), 1.5, "must be in [0, 1]"),
        (Allowed(ge=0, le=1), 1.0, None),
        (Allowed(gt=0, lt=90), 90.0, "must be in (0, 90)"),
        (Allowed(ge=0, lt=1), 0.999, None),
        (Allowed(gt=1), 1.0, "must be > 1"),
        (Allowed(ge=0, le=math.pi), 3.2, "must be in [0, 3.14159]"),
        (Allowed(gt=0), 1e-9, None),
        (Allowed(), float("nan"), "must be a finite number"),
        (Allowed(ge=0), float("inf"), "must be a finite number"),
        (Allowed(ge=0), "ten", "must be a number"),
        (Allowed(ge=1, power_of_two=True), 4, None),
        (Allowed(ge=1, power_of_two=True), 6, "must be a power of two (1, 2, 4, ...)"),
        (Allowed(ge=1), (8, 0, 32), "every entry must be >= 1"),
        (Allowed(ge=0, lt=1, length=2), (0.9,), "must have 2 entries"),
        (Allowed(length=2, ordered=True), (0.1, -0.1), "must be [low, high] with low <= high"),
        (Allowed(length=2, ordered=True), (-0.1, 0.1), None),
        (Allowed(choices=("a", "b")), "c", "must be one of a, b"),
        (Allowed(choices=("a", "b")), None, None),
        (Allowed(path="dir"), "/no/such/dir", "does not exist"),
        (Allowed(path="output_file", suffix=".png"), "curve.jpg", "must end in .png"),
    ],
)
def test_allowed_states_what_it_allows(rule, value, problem):
    assert rule.problem(value) == problem


def test_choices_are_read_from_the_registry_when_checking():
    registry = ["gantry"]
    rule = Allowed(choices=lambda: registry)
    assert rule.problem("panda") == "must be one of gantry"
    registry.append("panda")
    assert rule.problem("panda") is None


@dataclass
class _Inner:
    low: float = setting(0.1, ge=0)
    high: float = setting(0.2, ge=0)

    def constraints(self):
        if self.low > self.high:
            yield Violation("high", self.high, f"must be >= low ({self.low:g})")


@dataclass
class _Outer:
    count: int = setting(3, ge=1)
    inner: _Inner = field(default_factory=_Inner)
    undeclared: float = 1.0


def test_validate_walks_nested_dataclasses_with_dotted_keys():
    assert validate(_Outer()) == []
    bad = _Outer(count=0, inner=_Inner(low=-1.0), undeclared=float("inf"))
    assert [str(v) for v in validate(bad, "run")] == [
        "run.count=0: must be >= 1",
        "run.inner.low=-1.0: must be >= 0",
        "run.undeclared=inf: must be a finite number",
    ]
    # Cross-field rules run once the fields themselves are valid.
    assert [str(v) for v in validate(_Outer(inner=_Inner(low=0.5, high=0.25)))] == [
        "inner.high=0.25: must be >= low (0.5)"
    ]
    extra = _Outer()
    extra.inner.colour = "red"  # what OmegaConf.to_object leaves for a ``+inner.colour=red`` override
    assert [str(v) for v in validate(extra)] == ["inner.colour=red: unknown key; _Inner has low, high"]


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_every_numeric_and_choice_field_declares_what_it_allows(algo):
    cfg = TrainConfig(algo=algo_config(algo))
    assert validate(cfg) == []  # the defaults are valid
    undeclared = []
    for key, f, _ in fields_of(cfg):
        kind = str(f.type)  # the annotation: "int", "float | None", "tuple[int, ...]", "str", "list[str] | None"
        declarable = any(t in kind for t in ("int", "float", "str")) and not kind.startswith("list")
        if declarable and allowed(f) is None and key not in FREE_TEXT:
            undeclared.append(key)
    assert undeclared == []
    assert len([k for k, f, _ in fields_of(cfg) if allowed(f) is not None]) >= 70


@pytest.mark.parametrize(
    ("group", "options"),
    [
        (g, sorted(p.stem for p in (CONF / g).glob("*.yaml")))
        for g in ("algo", "env", "robot", "noise", "detector", "logger", "experiment")
    ],
)
def test_every_shipped_config_option_is_valid(group, options):
    for option in options:
        base = ["algo=ddpg"] if group == "noise" else []  # ddpg takes every noise (sac only none)
        assert check_overrides([*base, f"{group}={option}"], CONF) is None, option


def test_library_checks_read_the_same_declarations():
    with pytest.raises(ValueError, match=r"^max_tilt_deg=90.0: must be in \(0, 90\)$"):
        GraspCriteria(max_tilt_deg=90.0).validate()
    with pytest.raises(ValueError, match=r"^lift_height=0.1: must be >= min_lift \+ 0.02 m \(0.11\)$"):
        GraspCriteria(min_lift=0.09).validate()
    from pharmapick.sim.catalogue import Catalogue

    with pytest.raises(ValueError, match=r"^scene 'x': n_boxes=11: must be <= 10, the distinct drugs available"):
        SceneConfig(name="x", n_boxes=11).validate(Catalogue())
    with pytest.raises(ValueError, match=r"^scene 'x': layout=pile: must be one of scatter, clutter, tote$"):
        SceneConfig(name="x", layout="pile").validate(Catalogue())


def test_one_line_parser_and_checked_types(capsys):
    parser = OneLineParser(prog="tool")
    parser.add_argument("--window", type=checked(int, Allowed(ge=1)), default=50)
    assert parser.parse_or_status(["--window", "3"]).window == 3
    assert parser.parse_or_status(["--window", "0"]) == 2
    assert parser.parse_or_status(["--window", "x"]) == 2
    assert parser.parse_or_status(["--bogus"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "error: argument --window: 0: must be >= 1 (tool --help)",
        "error: argument --window: 'x' is not an int (tool --help)",
        "error: unrecognized arguments: --bogus (tool --help)",
    ]
    with pytest.raises(argparse.ArgumentTypeError, match="2.5: must be in"):
        checked(float, Allowed(ge=0, le=1))("2.5")
